"""Rows for the motion advisor (Driving with Advice): SIP (QA SFT) and DAG (GRPO).

Both stages read BEV scenes (:mod:`laviplan.data.scenes`; the advisor sees the scene's raster
``image``) and put the ego status in the prompt text. They are ``data.builder`` entries, so the
same ``laviplan sft`` / ``laviplan rft`` commands and trainers run them:

- ``advice_sip`` (``laviplan sft``): one row per teacher QA line of ``data.options.qa`` (written
  by ``laviplan advisor label``), plus one *decision* row per scene whose teacher answered
  ``next_action``: the DAG prompt with target ``<think>{teacher rationale}</think><answer>{teacher
  primitive}</answer>``. The decision rows teach the answer layout that DAG then rewards.
- ``advice_dag`` (``laviplan rft``): one prompt per scene, with the expert primitive in the
  ``primitive`` column that :func:`laviplan.rewards.binary_alignment_reward` reads.

``data.annotations`` is the scenes JSONL; options (``data.options``) are validated strictly by
:class:`AdviceDataOptions`.

Which scenes (:func:`scene_pool`, a rule that cannot leak): a scene whose ``split`` field is
``test`` (or ``val``) is held out and never becomes a SIP or DAG row; every other scene (``train``,
or no ``split``, as in converted NAVSIM) is in the **SIP pool** iff
:func:`laviplan.data.splits.split_unit` of its drive (sha256 of its ``log_name`` when it has one,
so that the frames of one drive, as converted NAVSIM logs or synth-bev follow-up frames, share a
pool; else of its token) is below ``sip_fraction`` (0.8), otherwise in the **DAG pool**. SIP trains on the SIP pool and DAG on the DAG pool by default, so the
GRPO prompts are scenes the SIP model never saw; ``laviplan rft`` also checks the DAG prompts
against the SIP model's ``train_ids.json`` (scene tokens) and refuses an overlap unless
``data.allow_overlap``.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError

from laviplan.answers import format_completion, read_action
from laviplan.config import ConfigError, StrictModel
from laviplan.data.teacher import QUESTION_IDS

__all__ = [
    "AdviceDataOptions",
    "DAG_INSTRUCTION",
    "QUESTION_IDS",
    "ego_status_text",
    "BEV_LEGEND",
    "teacher_context",
    "template_qa",
    "dag_prompt_text",
    "sip_rows",
    "dag_rows",
    "load_scene_split",
    "scene_pool",
    "select_scenes",
    "dag_prompt_rows",
]

DAG_INSTRUCTION = (
    "You are the motion advisor of the ego vehicle. The image is a bird's-eye view of the scene, "
    "ego vehicle at the centre facing up. Reason about the scene inside <think></think>, then give "
    "one motion primitive inside <answer></answer> as <Direction, Speed>, with Direction one of "
    "Straight, Left, Right, LeftChange, RightChange and Speed one of Acc, Dec, Keep, Stop."
)

class AdviceDataOptions(StrictModel):
    """``data.options`` of the advice builders."""

    qa: str | None = Field(None, description="SIP: teacher QA JSONL from `laviplan advisor label`")
    scene_split: Literal["sip", "dag", "train", "val"] | None = Field(
        None,
        description="which scenes: sip / dag = the hashed pools of the non-held-out scenes (default: the "
        "builder's own pool, so SIP and DAG never share a scene); train = both pools; val = the generator's val "
        "scenes. Test scenes are never training rows",
    )
    sip_fraction: float = Field(
        0.8, gt=0, lt=1, description="share of non-held-out scenes (by sha256 of the token) in the SIP pool"
    )
    rationale: list[str] = Field(
        default_factory=lambda: ["traffic_ahead", "stop"],
        description="SIP decision rows: question ids whose teacher answers form the <think> text",
    )
    decision_rows: bool = Field(True, description="SIP: add one decision row per scene")
    qa_rows: bool = Field(True, description="SIP: add one row per QA line")
    decision_balance: float = Field(
        0.0, ge=0.0, le=1.0,
        description="SIP: repeat the decision rows of rarer teacher primitives. A row whose primitive labels n_c "
        "of the pool's decision rows appears round((n_max / n_c) ** decision_balance) times, at most "
        "decision_max_repeat (0: every row once; 1: every primitive about as often as the most common, up to the "
        "cap), so a fixed number of SIP steps sees the rare manoeuvres (lane changes) more often",
    )
    decision_max_repeat: int = Field(8, ge=1, description="SIP: the most copies decision_balance makes of one row")
    qa_questions: list[str] | None = Field(
        None, description="SIP: keep QA rows of these question ids only (None: every question)"
    )
    qa_status: bool = Field(
        True,
        description="SIP: QA rows open with the ego-status line. False: the question alone, so the picture is "
        "the only source of the answer (a text-free curriculum). The status line (speed, acceleration, limit, "
        "command) nearly identifies a scene, and with it a tiny twin learnt the stop question's rows from the "
        "text (train loss 0.04, held-out image-use gap 0.0000); without it, at 64 image tokens, it read the "
        "picture (gap 0.11 after 800 steps)",
    )


def _options(data: Any) -> AdviceDataOptions:
    try:
        return AdviceDataOptions.model_validate(getattr(data, "options", None) or {})
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        raise ConfigError(f"data.options.{key}: {err['msg']}") from None


def ego_status_text(scene: Any) -> str:
    """One line of ego status for the prompt: speed and acceleration (measured from the past), the
    speed limit where the map gives one, and the driving command."""
    v = scene.ego.speed
    a = scene.ego.acceleration[0]
    cmd = {"left": "turn left", "right": "turn right", "straight": "go straight"}.get(scene.command, "none")
    limit = "" if scene.speed_limit is None else f", speed limit {scene.speed_limit:.1f} m/s"
    return f"Ego speed {v:.1f} m/s, acceleration {a:+.1f} m/s^2{limit}, driving command: {cmd}."


#: How to read the BEV picture (:func:`laviplan.data.raster.render_bev`), for a model teacher.
BEV_LEGEND = (
    "The image is a bird's-eye view around the ego vehicle, which is the blue box near the bottom, facing up. "
    "Red: the other road users now (vehicles brightest, pedestrians dimmer, work-zone objects dim); a lane "
    "tinted dim red has a red traffic light. Blue: where the ego and the others were 0.5, 1.0 and 1.5 s ago "
    "(older is darker), so a box without a blue trail is standing still. Green: the road (dim), the "
    "intersection box (brighter), lane edges, stop lines (bright bars) and the route (the brightest line)."
)


def teacher_context(scene: Any) -> str:
    """What a model teacher is told besides the image: how to read it, and the ego status line of
    the advisor's prompt. Nothing else of the scene (its facts, the expert) reaches the teacher."""
    return f"{BEV_LEGEND}\n{ego_status_text(scene)}"


def template_qa(scene: Any) -> list[tuple[str, str, str, str]]:
    """The template teacher: ``(question_id, family, question, answer)`` from scene ground truth.

    Synthetic scenes carry templated QA (``scene.qa``); they are the answers. A scene without
    them (e.g. converted from NAVSIM) gets its expert primitive (:func:`laviplan.data.scenes.expert_action`,
    read against the map) as the ``next_action`` answer.
    """
    out = []
    seen: dict[str, int] = defaultdict(int)
    for pair in scene.qa or []:
        qid = QUESTION_IDS.get(pair.question, f"{pair.family}_{seen[pair.family]}")
        seen[pair.family] += 1
        out.append((qid, pair.family, pair.question, pair.answer))
    if not any(q[0] == "next_action" for q in out):
        from laviplan.actions import format_action
        from laviplan.data.scenes import expert_action

        out.append(("next_action", "driving", "What should the ego vehicle do next?", format_action(expert_action(scene))))
    return out


def dag_prompt_text(scene: Any) -> str:
    return f"{DAG_INSTRUCTION}\n{ego_status_text(scene)}"


def _user(text: str) -> list[dict[str, Any]]:
    return [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": text}]}]


def scene_pool(scene: Any, sip_fraction: float = 0.8) -> str:
    """``test`` / ``val`` (the scene's own ``split`` field: held out), else ``sip`` iff
    ``split_unit(drive) < sip_fraction``, else ``dag``; the drive is the scene's ``log_name`` when
    set (every frame of a drive in one pool), else its token."""
    from laviplan.data.splits import split_unit

    if scene.split in ("test", "val"):
        return scene.split
    return "sip" if split_unit(getattr(scene, "log_name", None) or scene.token) < sip_fraction else "dag"


def select_scenes(scenes: list[Any], split: str, sip_fraction: float = 0.8) -> list[Any]:
    """The scenes in ``split``: ``sip`` / ``dag`` (:func:`scene_pool`), ``train`` (both pools:
    every scene not marked val or test), ``val`` / ``test`` (the scenes' ``split`` field) or
    ``all``."""
    if split in ("sip", "dag"):
        return [s for s in scenes if scene_pool(s, sip_fraction) == split]
    if split == "train":
        return [s for s in scenes if s.split not in ("val", "test")]
    if split == "all":
        return list(scenes)
    return [s for s in scenes if s.split == split]


def load_scene_split(data: Any, split: str, sip_fraction: float = 0.8) -> tuple[list[Any], Path]:
    """Scenes of ``data.annotations`` in ``split`` (:func:`select_scenes`; with images), and the
    scenes file's folder."""
    from laviplan.data.scenes import read_scenes

    path = Path(data.annotations if isinstance(data.annotations, str) else data.annotations[0])
    if not path.is_file():
        raise ConfigError(f"data.annotations: scenes file not found: {path}")
    scenes = select_scenes(read_scenes(path), split, sip_fraction)
    if not scenes:
        raise ConfigError(f"0 scenes after filtering: data.annotations={path} -> data.options.scene_split={split}")
    root = Path(data.images_root) if data.images_root else path.parent
    for s in scenes:
        if not s.image:
            raise ConfigError(f"scene {s.token}: no `image` (render rasters with `laviplan data synth-bev`)")
        if not (root / s.image).is_file():
            raise ConfigError(f"scene {s.token}: image not found: {root / s.image}")
    return scenes, root


def _training_scenes(data: Any, opts: AdviceDataOptions, default: str) -> tuple[list[Any], Path, str]:
    split = opts.scene_split or default
    scenes, root = load_scene_split(data, split, opts.sip_fraction)
    return scenes, root, split


def sip_rows(data: Any, seed: int, with_completion: bool = True) -> list[dict[str, Any]]:
    """SIP rows: teacher QA (``data.options.qa``) joined to scenes by token (see module doc)."""
    from laviplan.data.teacher import read_qa

    opts = _options(data)
    if not opts.qa:
        raise ConfigError("data.options.qa: the SIP builder needs the teacher QA file (laviplan advisor label)")
    if not Path(opts.qa).is_file():
        raise ConfigError(f"data.options.qa: file not found: {opts.qa}")
    scenes, root, split = _training_scenes(data, opts, "sip")
    by_token = {s.token: s for s in scenes}
    answers: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for r in read_qa(opts.qa):
        if r.get("token") in by_token:
            answers[r["token"]][r["question_id"]] = r
    rows: list[dict[str, Any]] = []
    decisions: list[tuple[dict[str, Any], str]] = []
    for token, scene in by_token.items():
        qa = answers.get(token, {})
        image = [str(root / scene.image)]
        status = ego_status_text(scene)
        if opts.qa_rows:
            for qid, r in qa.items():
                if opts.qa_questions is not None and qid not in opts.qa_questions:
                    continue
                rows.append({
                    "id": f"{token}/{qid}",
                    "source_id": token,
                    "prompt": _user(f"{status}\n{r['question']}" if opts.qa_status else r["question"]),
                    "images": image,
                    "completion": [{"role": "assistant", "content": r["answer"]}],
                })
        action = read_action(qa["next_action"]["answer"]) if "next_action" in qa else None
        if opts.decision_rows and action is not None:
            think = " ".join(qa[q]["answer"] for q in opts.rationale if q in qa) or "The scene is clear."
            from laviplan.actions import format_action

            label = format_action(action)
            row = {
                "id": f"{token}/decision",
                "source_id": token,
                "prompt": _user(dag_prompt_text(scene)),
                "images": image,
                "completion": [{"role": "assistant", "content": format_completion(think, label)}],
            }
            rows.append(row)
            decisions.append((row, label))
    rows += _balance_copies(decisions, opts.decision_balance, opts.decision_max_repeat)
    if not rows:
        raise ConfigError(f"0 SIP rows: no QA line of {opts.qa} matches a scene of {data.annotations} ({split})")
    return rows


def balance_repeats(labels: list[str], balance: float, max_repeat: int) -> dict[str, int]:
    """Copies per class for ``data.options.decision_balance``: round((n_max / n_c) ** balance),
    at most ``max_repeat``.

    >>> balance_repeats(["a"] * 9 + ["b"] * 4 + ["c"], 0.5, 8)
    {'a': 1, 'b': 2, 'c': 3}
    >>> balance_repeats(["a"] * 9 + ["b"] * 4 + ["c"], 1.0, 4)
    {'a': 1, 'b': 2, 'c': 4}
    """
    counts = Counter(labels)
    top = max(counts.values(), default=0)
    return {c: min(max_repeat, max(1, round((top / n) ** balance))) for c, n in counts.items()}


def _balance_copies(decisions: list[tuple[dict[str, Any], str]], balance: float,
                    max_repeat: int) -> list[dict[str, Any]]:
    """The extra copies of the decision rows (ids ``<token>/decision#k``, k = 2, 3, ...)."""
    if balance <= 0 or not decisions:
        return []
    repeats = balance_repeats([label for _, label in decisions], balance, max_repeat)
    return [{**row, "id": f"{row['id']}#{k}"} for row, label in decisions for k in range(2, repeats[label] + 1)]


def dag_prompt_rows(scenes: list[Any], root: Path) -> list[dict[str, Any]]:
    """One DAG prompt row per scene (``id`` = token), the expert primitive (read from the logged
    trajectory, :func:`laviplan.data.scenes.expert_action`) in ``primitive``: BAR's target; also
    the rows ``eval advice`` generates from."""
    from laviplan.actions import format_action
    from laviplan.data.scenes import expert_action

    rows = []
    for s in scenes:
        primitive = format_action(expert_action(s))
        rows.append({
            "id": s.token,
            "prompt": _user(dag_prompt_text(s)),
            "images": [str(root / s.image)],
            "primitive": primitive,
        })
    return rows


def dag_rows(data: Any, seed: int, with_completion: bool = False) -> list[dict[str, Any]]:
    """DAG rows: one prompt per scene of the DAG pool (``data.options.scene_split``, default ``dag``)."""
    opts = _options(data)
    scenes, root, _ = _training_scenes(data, opts, "dag")
    return dag_prompt_rows(scenes, root)
