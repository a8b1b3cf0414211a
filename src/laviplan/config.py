"""Strict configs: pydantic models, YAML files, dotted CLI overrides, run directories.

Every config model derives from :class:`StrictModel` (``extra="forbid"``), so a misspelt key is an
error, never a silently ignored setting. :func:`load_config` reads a YAML file, applies dotted
overrides such as ``train.lr=1e-5`` (values parsed with ``yaml.safe_load``), validates, and raises
:class:`ConfigError` with one line that names the key. The CLI turns that into exit code 2.

Example (``tests/test_config.py`` runs the same)::

    class Train(StrictModel):
        lr: float = 1e-4

    class Cfg(StrictModel):
        train: Train = Field(default_factory=Train)

    load_config(Cfg, "run.yaml", ["train.lr=3e-5"]).train.lr    # 3e-05
    load_config(Cfg, "run.yaml", ["train.lrr=1"])
    # ConfigError: unknown key 'train.lrr' (did you mean 'train.lr'?)

Inheritance (the one statement of its rules; docs/configuration.md repeats it): a file may start
with ``extends: base.yaml``, a path relative to the file's own folder. The base is read first (it
may extend another: chains are allowed, a cycle is an error naming the files in it), then the
file is merged over it: where both hold a mapping the two are merged key by key; any other value
(a scalar, a list, null) from the file replaces the base's whole, so a list is never appended to.
Overrides apply after the merge. An error about a key (unknown, wrong type) names the file that
set it, which may be a base.
"""

from __future__ import annotations

import datetime as _dt
import difflib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

__all__ = [
    "ConfigError",
    "StrictModel",
    "load_config",
    "resolve_yaml",
    "apply_overrides",
    "dump_config",
    "make_run_dir",
    "LATEST",
    "latest_link",
    "link_latest",
    "write_json_atomic",
    "write_text_atomic",
    "MetricsLogger",
    "iter_jsonl",
]

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A configuration mistake: unknown key, wrong type, missing file. One line, names the key."""


class StrictModel(BaseModel):
    """Base for every config section: unknown keys are errors, assignments are validated."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, protected_namespaces=())


def _read_yaml(path: str | os.PathLike) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: invalid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a mapping, got {type(data).__name__}")
    return data


#: The key that names a file's base (see the module doc); read from files only, never an override.
EXTENDS = "extends"

Origins = dict[tuple[str, ...], str]


def _leaves(data: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """The dotted paths of ``data``'s values that are not non-empty mappings."""
    out: list[tuple[str, ...]] = []
    for key, value in data.items():
        path = (*prefix, str(key))
        if isinstance(value, dict) and value:
            out += _leaves(value, path)
        else:
            out.append(path)
    return out


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``: mappings merged key by key, any other value replaced whole."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _base_of(p: Path, base_ref: Any) -> Path | None:
    """The file ``p``'s ``extends`` value names (None: it names none); an error names ``p``."""
    if base_ref is None:
        return None
    if not isinstance(base_ref, str) or not base_ref.strip():
        raise ConfigError(f"{p}: {EXTENDS} must be the path of a base config, got {base_ref!r}")
    base_path = Path(os.path.normpath(p.parent / base_ref))
    if not base_path.is_file():
        raise ConfigError(f"{p}: {EXTENDS}: config file not found: {base_path}")
    return base_path


def _resolve_yaml(path: str | os.PathLike, chain: tuple[Path, ...] = ()) -> tuple[dict[str, Any], Origins]:
    """``path`` with its ``extends`` chain merged in, and the file that set each value."""
    p = Path(path)
    here = p.resolve()
    if here in chain:
        names = [str(c) for c in chain[chain.index(here):]] + [str(here)]
        raise ConfigError(f"extends cycle: {' -> '.join(names)}")
    data = _read_yaml(p)
    base_path = _base_of(p, data.pop(EXTENDS, None))
    own = {leaf: str(p) for leaf in _leaves(data)}
    if base_path is None:
        return data, own
    base, base_origins = _resolve_yaml(base_path, (*chain, here))
    merged = _merge(base, data)
    origins = {leaf: own.get(leaf) or base_origins[leaf] for leaf in _leaves(merged)}
    return merged, origins


def yaml_chain(path: str | os.PathLike) -> list[Path]:
    """``path`` and the files of its ``extends`` chain, the file itself first."""
    out = [Path(path)]
    while (nxt := _base_of(out[-1], _read_yaml(out[-1]).get(EXTENDS))) is not None:
        if nxt.resolve() in {q.resolve() for q in out}:
            raise ConfigError(f"extends cycle: {' -> '.join(str(q) for q in (*out, nxt))}")
        out.append(nxt)
    return out


def resolve_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """The mapping ``path`` stands for once its ``extends`` chain is merged (not validated)."""
    return _resolve_yaml(path)[0]


def _source_of(loc: list[str], origins: Origins, top: str) -> str:
    """The file that set the value at ``loc`` (its longest recorded prefix), else ``top``."""
    for n in range(len(loc), 0, -1):
        origin = origins.get(tuple(loc[:n]))
        if origin is not None:
            return origin if origin == top else f"{origin} (extended by {top})"
    return top


def _known_fields(model: type[BaseModel], parts: list[str]) -> list[str] | None:
    """Field names valid at the dotted location ``parts`` of ``model`` (None if unknowable)."""
    cls: Any = model
    for part in parts:
        fields = getattr(cls, "model_fields", None)
        if fields is None or part not in fields:
            return None
        ann = fields[part].annotation
        # Optional[Sub] / Sub | None: take the BaseModel member.
        args = getattr(ann, "__args__", None)
        if args:
            subs = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
            ann = subs[0] if subs else ann
        cls = ann
    fields = getattr(cls, "model_fields", None)
    return list(fields) if fields is not None else None


def apply_overrides(data: dict[str, Any], overrides: list[str] | None) -> dict[str, Any]:
    """Apply ``a.b.c=value`` overrides to a nested dict (values parsed by ``yaml.safe_load``)."""
    out = json.loads(json.dumps(data, default=str)) if data else {}
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"override '{item}' must look like key.path=value")
        key, _, raw = item.partition("=")
        key = key.strip()
        if not key or any(not p for p in key.split(".")):
            raise ConfigError(f"override '{item}' has an empty key")
        try:
            value = yaml.safe_load(raw) if raw.strip() else None
        except yaml.YAMLError:
            value = raw
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            elif not isinstance(nxt, dict):
                raise ConfigError(f"override '{key}': '{part}' is a value, not a section")
            node = nxt
        node[parts[-1]] = value
    return out


def _format_validation_error(
    exc: ValidationError, model: type[BaseModel], source: str, origins: Origins | None = None
) -> str:
    err = exc.errors()[0]
    loc = [str(p) for p in err.get("loc", ())]
    key = ".".join(loc) or "<root>"
    if source and origins:
        source = _source_of(loc, origins, source)
    prefix = f"{source}: " if source else ""
    if err.get("type") == "extra_forbidden":
        known = _known_fields(model, loc[:-1]) or []
        hint = difflib.get_close_matches(loc[-1], known, n=1)
        parent = ".".join(loc[:-1])
        suggestion = f" (did you mean '{parent + '.' if parent else ''}{hint[0]}'?)" if hint else ""
        if not hint and known:
            suggestion = f" (known keys: {', '.join(known)})"
        return f"{prefix}unknown key '{key}'{suggestion}"
    if err.get("type") == "missing":
        return f"{prefix}missing required key '{key}'"
    value = err.get("input")
    shown = repr(value)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    more = f" (+{len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{prefix}{key}: {err.get('msg')} (got {shown}){more}"


def load_config(
    model: type[M], path: str | os.PathLike | None, overrides: list[str] | None = None
) -> M:
    """Read ``path`` (YAML, its ``extends`` chain merged in; may be None for defaults), apply dotted
    ``overrides``, validate. An error names the key and the file that set it."""
    data, origins = _resolve_yaml(path) if path is not None else ({}, {})
    top = str(path) if path else ""
    for item in overrides or []:  # a key an override sets is the loaded file's, as before there were bases
        key = tuple(item.partition("=")[0].strip().split("."))
        origins = {k: v for k, v in origins.items() if k[: len(key)] != key}
        origins[key] = top
    data = apply_overrides(data, overrides)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, model, top, origins)) from None


def dump_config(cfg: BaseModel) -> str:
    """The resolved config as YAML (what gets written to ``run_dir/config.yaml``)."""
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)


# --------------------------------------------------------------------------- files


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace`` (never half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    return write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


#: Name of the link to a command's newest complete run of a name: ``<root>/<command>/<name>/latest``.
LATEST = "latest"


def _is_stamped_run(path: Path, name: str) -> bool:
    """``<YYYYmmdd-HHMMSS>[-k]_<name>``: a run folder :func:`make_run_dir` made for ``name``."""
    import re

    return bool(re.fullmatch(r"\d{8}-\d{6}(-\d+)?_" + re.escape(name), path.name)) and path.is_dir()


def _run_order(path: Path) -> tuple[str, int]:
    """Sort key of a stamped run folder: its timestamp, then its same-second suffix (-2, -3, ...)."""
    stamp, _, _ = path.name.partition("_")
    base, _, k = stamp[9:].partition("-")
    return stamp[:9] + base, int(k or 1)


def make_run_dir(
    command: str,
    name: str,
    output_dir: str | os.PathLike | None = None,
    resume: bool = False,
    root: str | os.PathLike = "outputs",
) -> Path:
    """Create (or, with ``resume``, find) the run directory.

    Default layout: ``<root>/<command>/<timestamp>_<name>/`` (a second run of the same recipe gets
    its own folder; :func:`link_latest` points ``<root>/<command>/<name>/latest`` at the newest
    complete one). An existing ``output_dir`` is refused unless ``resume`` is set; ``resume``
    without an explicit ``output_dir`` picks the newest ``<timestamp>_<name>`` run of that
    command, and is an error when there is none.
    """
    if output_dir is not None:
        run = Path(output_dir)
        if run.exists() and any(run.iterdir()) and not resume:
            raise ConfigError(
                f"output_dir '{run}' already exists; set resume=true to continue it "
                "or choose another output_dir"
            )
        if resume and not run.exists():
            raise ConfigError(f"resume=true but output_dir '{run}' does not exist")
        run.mkdir(parents=True, exist_ok=True)
        return run
    base = Path(root) / command
    if resume:
        runs = sorted((p for p in base.glob(f"*_{name}") if _is_stamped_run(p, name)), key=_run_order) \
            if base.exists() else []
        if not runs:
            raise ConfigError(f"resume=true but no earlier run named '{name}' under {base}")
        return runs[-1]
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    run = base / f"{stamp}_{name}"
    suffix = 1
    while run.exists():
        suffix += 1
        run = base / f"{stamp}-{suffix}_{name}"
    run.mkdir(parents=True)
    return run


def latest_link(command: str, name: str, root: str | os.PathLike = "outputs") -> Path:
    """``<root>/<command>/<name>/latest``: where the next stage's recipe finds this stage's output."""
    return Path(root) / command / name / LATEST


def link_latest(run_dir: str | os.PathLike, command: str, name: str, output_dir: str | os.PathLike | None = None,
                root: str | os.PathLike = "outputs") -> Path | None:
    """Point ``<root>/<command>/<name>/latest`` at ``run_dir``, a run that has just completed.

    Only runs in the default layout (no explicit ``output_dir``) are linked. The link is relative
    (``../<timestamp>_<name>``), so the outputs folder can move, and it is replaced atomically
    (a new link renamed over the old one): a reader sees the previous run or this one, never none.
    Returns the link, or None when nothing was linked.
    """
    if output_dir is not None:
        return None
    run = Path(run_dir)
    link = latest_link(command, name, root)
    if run.resolve().parent != link.parent.parent.resolve():
        return None
    link.parent.mkdir(parents=True, exist_ok=True)
    tmp = link.with_name(f".{LATEST}.{os.getpid()}.tmp")
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    os.symlink(os.path.join("..", run.name), tmp, target_is_directory=True)
    os.replace(tmp, link)
    return link


def iter_jsonl(
    path: str | os.PathLike,
    error: type[Exception] = ConfigError,
    what: str = "file",
    drop_truncated_tail: bool = False,
):
    """Yield ``(line_number, dict)`` for each non-empty line of a JSONL file.

    Errors are ``error`` instances naming the file and line: a missing file, invalid JSON, a line
    that is not an object. ``drop_truncated_tail`` forgives an unparseable *last* line (what a
    killed writer leaves behind) with a warning, for append-only files that are resumed.
    """
    import logging

    p = Path(path)
    if not p.is_file():
        raise error(f"{what} not found: {p}")
    lines = p.read_text(encoding="utf-8").splitlines()
    last = max((i for i, line in enumerate(lines, 1) if line.strip()), default=0)
    for no, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            if drop_truncated_tail and no == last:
                logging.getLogger(__name__).warning("%s: dropping truncated last line %d (interrupted run)", p, no)
                return
            raise error(f"{p} line {no}: invalid JSON ({exc.msg})") from None
        if not isinstance(obj, dict):
            raise error(f"{p} line {no}: expected a JSON object")
        yield no, obj


class MetricsLogger:
    """Append-only JSONL metrics (one flushed line per record), written by rank 0 only."""

    def __init__(self, path: str | os.PathLike, enabled: bool = True):
        self.path = Path(path)
        self.enabled = enabled
        if enabled:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    def log(self, record: dict[str, Any]) -> None:
        if not self.enabled:
            return
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(record, default=_json_default) + "\n")

    @staticmethod
    def drop_after(path: str | os.PathLike, step: int) -> None:
        """Keep only the records of steps ``<= step`` (a resumed run logs the later ones again);
        a line cut short by a killed process is dropped too."""
        p = Path(path)
        if not p.is_file():
            return
        lines = [line for line in p.read_text(encoding="utf-8").splitlines() if line.strip()]

        def keep(line: str) -> bool:
            try:
                return json.loads(line).get("step", 0) <= step
            except json.JSONDecodeError:
                return False

        kept = [line for line in lines if keep(line)]
        if len(kept) != len(lines):
            write_text_atomic(p, "".join(line + "\n" for line in kept))

    @staticmethod
    def read(path: str | os.PathLike) -> list[dict[str, Any]]:
        rows = []
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                line = line.strip()
                if line:
                    rows.append(json.loads(line))
        return rows


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "item"):
        return obj.item()
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return str(obj)
