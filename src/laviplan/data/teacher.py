"""Teacher labelling for the motion advisor's SIP stage (Driving with Advice, stage 1).

A teacher answers two query families per scene, *semantic* ("What is the traffic condition
ahead?") and *driving* ("Should the ego vehicle prepare for a right turn? Why?"). The answers
become QA SFT rows for the compact advisor. Three teachers:

- ``template``: answers from the scene's ground truth (offline default; no model needed). Its
  questions are the scene's own templated ones (:func:`laviplan.data.advice.template_qa`), with the
  same ids as :data:`DEFAULT_QUESTIONS`; synth-bev writes them naming only what its picture (the
  64 m window) and the advisor prompt show, and the last answer is the expert's primitive;
- ``endpoint``: any OpenAI-compatible chat endpoint, e.g. InternVL3-78B served by vLLM
  (``base_url`` + ``model``; retries with back-off);
- ``hf``: a local Hugging Face VLM folder, batched greedy generation.

Output is JSONL, one answer per line::

    {"token": ..., "question_id": ..., "family": "semantic" | "driving", "question": ...,
     "answer": ..., "teacher": "template" | "endpoint:<model>" | "hf:<path>"}

Labelling is resumable: lines already in the output file are skipped by ``(token, question_id)``,
and each answer is appended and flushed as soon as it exists, so a stopped run loses nothing.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any, Callable, Iterable, Literal

from pydantic import Field, model_validator

from laviplan.config import ConfigError, StrictModel

log = logging.getLogger(__name__)

__all__ = [
    "Question",
    "TeacherConfig",
    "DEFAULT_QUESTIONS",
    "parse_teacher_spec",
    "read_qa",
    "label_scenes",
    "EndpointTeacher",
]

Family = Literal["semantic", "driving"]


class Question(StrictModel):
    id: str = Field(description="stable id; the template teacher answers known ids")
    family: Family = Field(description="query family: semantic or driving")
    text: str = Field(description="the question put to the teacher")


DEFAULT_QUESTIONS: list[Question] = [
    Question(id="traffic_ahead", family="semantic", text="What is the traffic condition ahead?"),
    Question(id="road_type", family="semantic", text="What kind of road is the ego vehicle on?"),
    Question(id="prepare_left_turn", family="driving", text="Should the ego vehicle prepare for a left turn? Why?"),
    Question(id="prepare_right_turn", family="driving", text="Should the ego vehicle prepare for a right turn? Why?"),
    Question(id="lane_change", family="driving", text="Should the ego vehicle change lanes? Why?"),
    Question(id="stop", family="driving", text="Should the ego vehicle stop? Why?"),
    Question(
        id="next_action",
        family="driving",
        text="What should the ego vehicle do next? Answer with one motion primitive <Direction, Speed>, "
        "Direction one of Straight, Left, Right, LeftChange, RightChange and Speed one of Acc, Dec, Keep, Stop.",
    ),
]


class TeacherConfig(StrictModel):
    """Which teacher answers, and how."""

    kind: Literal["template", "endpoint", "hf"] = Field("template", description="teacher type")
    base_url: str | None = Field(None, description="endpoint: OpenAI-compatible base URL, e.g. http://localhost:8000/v1")
    model: str | None = Field(None, description="endpoint: served model name; hf: model folder or hub id")
    api_key_env: str = Field("OPENAI_API_KEY", description="endpoint: environment variable holding the API key")
    temperature: float = Field(0.0, ge=0.0, description="sampling temperature (endpoint, hf)")
    max_tokens: int = Field(256, gt=0, description="maximum answer length in tokens")
    timeout_s: float = Field(120.0, gt=0, description="endpoint: per-request timeout")
    max_retries: int = Field(5, ge=0, description="endpoint: retries on errors, with exponential back-off")
    batch_size: int = Field(8, gt=0, description="hf: generation batch size")
    questions: list[Question] = Field(default_factory=lambda: list(DEFAULT_QUESTIONS), description="questions asked per scene")

    @model_validator(mode="after")
    def _check(self) -> "TeacherConfig":
        if self.kind == "endpoint" and (not self.base_url or not self.model):
            raise ValueError("an endpoint teacher needs base_url and model")
        if self.kind == "hf" and not self.model:
            raise ValueError("an hf teacher needs model (a folder or hub id)")
        ids = [q.id for q in self.questions]
        if len(set(ids)) != len(ids):
            raise ValueError(f"question ids must be unique, got {ids}")
        return self

    @property
    def name(self) -> str:
        return "template" if self.kind == "template" else f"{self.kind}:{self.model}"


def parse_teacher_spec(spec: str, overrides: list[str] | None = None) -> TeacherConfig:
    """``template`` | ``endpoint:<base_url>@<model>`` | ``hf:<path>`` | a YAML file of :class:`TeacherConfig`.

    >>> parse_teacher_spec("endpoint:http://127.0.0.1:8000/v1@internvl3-78b").model
    'internvl3-78b'
    """
    from laviplan.config import load_config

    if spec.endswith((".yaml", ".yml")):
        return load_config(TeacherConfig, spec, overrides)
    data: list[str] = list(overrides or [])
    if spec == "template":
        data.append("kind=template")
    elif spec.startswith("endpoint:"):
        url, sep, model = spec[len("endpoint:") :].rpartition("@")
        if not sep or not url or not model:
            raise ConfigError(f"teacher '{spec}': expected endpoint:<base_url>@<model>")
        data += ["kind=endpoint", f"base_url={url}", f"model={model}"]
    elif spec.startswith("hf:"):
        data += ["kind=hf", f"model={spec[3:]}"]
    else:
        raise ConfigError(f"teacher '{spec}': expected template, endpoint:<url>@<model>, hf:<path> or a .yaml file")
    return load_config(TeacherConfig, None, data)


def read_qa(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Read a QA JSONL file (none yet: []); a truncated last line (a killed run) is dropped."""
    from laviplan.config import iter_jsonl

    if not Path(path).exists():
        return []
    return [row for _, row in iter_jsonl(path, what="QA file", drop_truncated_tail=True)]


# --------------------------------------------------------------------------- endpoint teacher


def _image_data_url(path: Path) -> str:
    mime = "image/png" if path.suffix.lower() == ".png" else "image/jpeg"
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode()}"


class EndpointTeacher:
    """An OpenAI-compatible ``/chat/completions`` client (standard library only)."""

    def __init__(self, cfg: TeacherConfig, sleep: Callable[[float], None] = time.sleep):
        self.cfg = cfg
        self.url = cfg.base_url.rstrip("/") + "/chat/completions"
        self.sleep = sleep

    def ask(self, question: str, image: Path | None, context: str) -> str:
        content: list[dict[str, Any]] = []
        if image is not None:
            content.append({"type": "image_url", "image_url": {"url": _image_data_url(image)}})
        content.append({"type": "text", "text": f"{context}\n{question}".strip()})
        body = json.dumps(
            {
                "model": self.cfg.model,
                "messages": [{"role": "user", "content": content}],
                "temperature": self.cfg.temperature,
                "max_tokens": self.cfg.max_tokens,
            }
        ).encode()
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(self.cfg.api_key_env)
        if key:
            headers["Authorization"] = f"Bearer {key}"
        delay = 1.0
        last: Exception | None = None
        for attempt in range(self.cfg.max_retries + 1):
            try:
                req = urllib.request.Request(self.url, data=body, headers=headers, method="POST")
                with urllib.request.urlopen(req, timeout=self.cfg.timeout_s) as resp:
                    payload = json.loads(resp.read().decode())
                answer = payload["choices"][0]["message"]["content"]
                if isinstance(answer, list):  # content parts
                    answer = "".join(p.get("text", "") for p in answer if isinstance(p, dict))
                return str(answer).strip()
            except urllib.error.HTTPError as exc:
                last = exc
                if 400 <= exc.code < 500 and exc.code not in (408, 429):
                    raise RuntimeError(f"teacher endpoint {self.url} refused the request: HTTP {exc.code}") from None
            except (urllib.error.URLError, TimeoutError, OSError, KeyError, IndexError, json.JSONDecodeError) as exc:
                last = exc
            if attempt < self.cfg.max_retries:
                log.warning("teacher endpoint error (%s); retry %d in %.0f s", last, attempt + 1, delay)
                self.sleep(delay)
                delay = min(delay * 2, 60.0)
        raise RuntimeError(f"teacher endpoint {self.url} failed after {self.cfg.max_retries + 1} tries: {last}")


# --------------------------------------------------------------------------- labelling loop


def label_scenes(
    scenes: Iterable[Any],
    cfg: TeacherConfig,
    out_path: str | os.PathLike,
    image_of: Callable[[Any], Path | None],
    context_of: Callable[[Any], str],
    template_qa: Callable[[Any], list[tuple[str, str, str, str]]] | None = None,
    hf_answer: Callable[[list[tuple[Any, Question]]], list[str]] | None = None,
) -> dict[str, int]:
    """Ask the teacher every question about every scene; append answers to ``out_path``.

    Scenes need a ``token``. ``image_of(scene)`` gives the image sent to the teacher and
    ``context_of(scene)`` the text put before each question (``laviplan advisor label`` uses
    :func:`laviplan.data.advice.teacher_context`: how to read the image, and the advisor prompt's
    ego status), so a model teacher knows only what the advisor's inputs show. The template teacher takes
    its questions and answers from ``template_qa(scene) -> [(id, family, question, answer)]``;
    the others ask ``cfg.questions``. Pairs already answered in ``out_path`` are skipped.
    Returns counts ``{"answered", "skipped"}``.
    """
    if cfg.kind == "template" and template_qa is None:
        raise ValueError("the template teacher needs template_qa")
    if cfg.kind == "hf" and hf_answer is None:
        raise ValueError("the hf teacher needs hf_answer")
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    previous = read_qa(out)
    done = {(r.get("token"), r.get("question_id")) for r in previous}
    if out.exists():  # rewrite without a possibly truncated tail before appending
        out.write_text("".join(json.dumps(r) + "\n" for r in previous), encoding="utf-8")
    todo: list[tuple[Any, Question, str | None]] = []
    for s in scenes:
        if cfg.kind == "template":
            items = [(Question(id=i, family=f, text=q), a) for i, f, q, a in template_qa(s)]
        else:
            items = [(q, None) for q in cfg.questions]
        todo += [(s, q, a) for q, a in items if (s.token, q.id) not in done]
    stats = {"answered": 0, "skipped": len(done)}
    endpoint = EndpointTeacher(cfg) if cfg.kind == "endpoint" else None
    batch = cfg.batch_size if cfg.kind == "hf" else 1
    from tqdm.auto import tqdm

    with open(out, "a", encoding="utf-8") as fh, tqdm(total=len(todo), desc=f"label ({cfg.name})", unit="qa") as bar:
        for start in range(0, len(todo), batch):
            chunk = todo[start : start + batch]
            if cfg.kind == "template":
                answers = [a for _, _, a in chunk]
            elif cfg.kind == "hf":
                answers = hf_answer([(s, q) for s, q, _ in chunk])
            else:
                answers = [endpoint.ask(q.text, image_of(s), context_of(s)) for s, q, _ in chunk]
            for (s, q, _), a in zip(chunk, answers):
                row = {"token": s.token, "question_id": q.id, "family": q.family, "question": q.text,
                       "answer": a, "teacher": cfg.name}
                fh.write(json.dumps(row) + "\n")
                fh.flush()
                stats["answered"] += 1
            bar.update(len(chunk))
    return stats
