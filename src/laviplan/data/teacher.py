"""Teacher labelling for the motion advisor's SIP stage (Driving with Advice, stage 1).

A teacher answers two query families per scene, *semantic* ("What is the traffic condition
ahead?") and *driving* ("Should the ego vehicle prepare for a right turn? Why?"). The answers
become QA SFT rows for the compact advisor. Three teachers:

- ``template``: answers from the scene's ground truth (offline default; no model needed). Its
  questions are the scene's own templated ones (:func:`laviplan.data.advice.template_qa`), with the
  same ids as :data:`DEFAULT_QUESTIONS`; synth-bev writes them naming only what its picture (the
  64 m window) and the advisor prompt show, and the last answer is the expert's primitive;
- ``perceived``: the same questions (synth-bev's templates), answered from the scene as a
  camera-bound model would perceive it (:func:`perceive`): agents beyond a range or hidden behind
  a nearer vehicle go unseen, a light is misread with a chance that rises with its distance, a stop
  line near the picture's top edge is missed, an agent's speed is judged with noise. It then
  drives synth-bev's rule-based driver on what it saw (:func:`perceived_plan`) and answers from
  that plan; it never reads the expert or the agents' future. Seeded (``seed``) and deterministic
  per scene; every row carries ``perception``, the scene's perception errors with their causes;
- ``endpoint``: any OpenAI-compatible chat endpoint, e.g. InternVL3-78B served by vLLM
  (``base_url`` + ``model``; retries with back-off);
- ``hf``: a local Hugging Face VLM folder, batched greedy generation.

Output is JSONL, one answer per line::

    {"token": ..., "question_id": ..., "family": "semantic" | "driving", "question": ...,
     "answer": ..., "teacher": "template" | "perceived" | "endpoint:<model>" | "hf:<path>"}

(the ``perceived`` teacher's rows also carry ``"perception": [{"cause", "object", ...}, ...]``).

Labelling is resumable: lines already in the output file are skipped by ``(token, question_id)``,
and each answer is appended and flushed as soon as it exists, so a stopped run loses nothing.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable, Iterable, Literal

import numpy as np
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
    "Perception",
    "perceive",
    "perceived_plan",
    "perceived_qa",
    "hard_to_perceive",
]

#: Stable ids of the synthetic scenes' templated questions (the template teacher's questions).
QUESTION_IDS = {
    "What is the traffic condition ahead?": "traffic_ahead",
    "What kind of road is the ego vehicle on?": "road_type",
    "Should the ego vehicle prepare for a left turn? Why?": "prepare_left_turn",
    "Should the ego vehicle prepare for a right turn? Why?": "prepare_right_turn",
    "Should the ego vehicle change lanes? Why?": "lane_change",
    "Should the ego vehicle stop? Why?": "stop",
    "What should the ego vehicle do next?": "next_action",
}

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

    kind: Literal["template", "perceived", "endpoint", "hf"] = Field(
        "template", description="teacher type: template (the scene's own answers, a perfect teacher), perceived "
        "(answers from what a camera-bound model perceives), endpoint, hf")
    seed: int = Field(0, description="perceived: the seed of its perception draws")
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
        return self.kind if self.kind in ("template", "perceived") else f"{self.kind}:{self.model}"


def parse_teacher_spec(spec: str, overrides: list[str] | None = None) -> TeacherConfig:
    """``template`` | ``perceived`` | ``endpoint:<base_url>@<model>`` | ``hf:<path>`` | a YAML file of :class:`TeacherConfig`.

    >>> parse_teacher_spec("endpoint:http://127.0.0.1:8000/v1@internvl3-78b").model
    'internvl3-78b'
    """
    from laviplan.config import load_config

    if spec.endswith((".yaml", ".yml")):
        return load_config(TeacherConfig, spec, overrides)
    data: list[str] = list(overrides or [])
    if spec in ("template", "perceived"):
        data.append(f"kind={spec}")
    elif spec.startswith("endpoint:"):
        url, sep, model = spec[len("endpoint:") :].rpartition("@")
        if not sep or not url or not model:
            raise ConfigError(f"teacher '{spec}': expected endpoint:<base_url>@<model>")
        data += ["kind=endpoint", f"base_url={url}", f"model={model}"]
    elif spec.startswith("hf:"):
        data += ["kind=hf", f"model={spec[3:]}"]
    else:
        raise ConfigError(f"teacher '{spec}': expected template, perceived, endpoint:<url>@<model>, hf:<path> or a .yaml file")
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
    its questions and answers from ``template_qa(scene) -> [(id, family, question, answer)]``,
    the perceived teacher from :func:`perceived_qa` (synth-bev scenes); the others ask ``cfg.questions``. Pairs already answered in ``out_path`` are skipped.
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
        elif cfg.kind == "perceived":
            items = [(Question(id=i, family=f, text=q), (a, e)) for i, f, q, a, e in perceived_qa(s, cfg.seed)]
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
            if cfg.kind in ("template", "perceived"):
                answers = [a for _, _, a in chunk]
            elif cfg.kind == "hf":
                answers = hf_answer([(s, q) for s, q, _ in chunk])
            else:
                answers = [endpoint.ask(q.text, image_of(s), context_of(s)) for s, q, _ in chunk]
            for (s, q, _), a in zip(chunk, answers):
                errors = None
                if cfg.kind == "perceived":
                    a, errors = a
                row = {"token": s.token, "question_id": q.id, "family": q.family, "question": q.text,
                       "answer": a, "teacher": cfg.name}
                if errors is not None:
                    row["perception"] = errors
                fh.write(json.dumps(row) + "\n")
                fh.flush()
                stats["answered"] += 1
            bar.update(len(chunk))
    return stats


# --------------------------------------------------------------------------- perceived teacher


@dataclass(frozen=True)
class Perception:
    """The camera of the ``perceived`` teacher: what it misses and misreads, and how often.

    Ranges are (sure, never) pairs in metres from the ego's front: an object nearer than the first
    is always seen, one beyond the second never, and the chance of seeing it falls linearly in
    between. A vehicle covering at least ``occlusion_cover`` of an object's bearing interval, seen
    from the ego's front, hides it. A light is misread (red as green or green as red) with the
    chance ``light_misread[1]`` per metre beyond ``light_misread[0]`` m to its stop line, at most
    ``light_misread[2]``. A stop line is missed with a chance rising linearly from 0 at
    ``stop_line_edge[0]`` m to ``stop_line_edge[2]`` at ``stop_line_edge[1]`` m (the picture's top
    edge). An agent's speed is judged with Gaussian noise of ``speed_noise[0] + speed_noise[1] d``
    m/s at distance ``d``; an error of ``speed_error`` m/s or more is recorded.
    """

    vehicle_range: tuple[float, float] = (18.0, 45.0)
    pedestrian_range: tuple[float, float] = (10.0, 28.0)
    static_range: tuple[float, float] = (15.0, 38.0)
    occlusion_cover: float = 0.5
    light_misread: tuple[float, float, float] = (5.0, 0.02, 0.5)
    stop_line_edge: tuple[float, float, float] = (15.0, 40.0, 0.8)
    speed_noise: tuple[float, float] = (0.5, 0.06)
    speed_error: float = 1.0


#: The stratum of scenes hard to perceive (``hard_to_perceive``): the corridor's half widths (m),
#: the far thresholds (m) and the far light's stop line (m), fixed before any measurement.
HARD_CORRIDOR, HARD_CORRIDOR_PED, HARD_FAR, HARD_FAR_PED, HARD_LIGHT = 2.5, 6.0, 20.0, 12.0, 15.0
VIEW_AHEAD = 48.0


def _front() -> float:
    from laviplan.metrics.pdms import FRONT

    return float(FRONT)


def _boxes_now(scene) -> np.ndarray:
    """(N, 4, 2) corners of every agent's box at t = 0."""
    from laviplan.metrics.geometry import box_corners

    if not scene.agents:
        return np.zeros((0, 4, 2))
    p = scene.agent_poses[:, 0]
    return box_corners(p, scene.agent_sizes[:, 0] / 2, scene.agent_sizes[:, 1] / 2, 0.0).reshape(-1, 4, 2)


def _distances(corners: np.ndarray) -> np.ndarray:
    """(N,) distance from the ego's front (FRONT, 0) to each box's nearest corner or centre."""
    front = np.array([_front(), 0.0])
    pts = np.concatenate([corners, corners.mean(1, keepdims=True)], 1)
    return np.hypot(*(pts - front).transpose(2, 0, 1)).min(1) if len(corners) else np.zeros(0)


def _hidden(corners: np.ndarray, dist: np.ndarray, types: np.ndarray, cover: float) -> np.ndarray:
    """(N,) True where a nearer vehicle covers at least ``cover`` of the box's bearing interval seen
    from the ego's front (only boxes ahead of it)."""
    front = np.array([_front(), 0.0])
    rel = corners - front
    ahead = rel[..., 0].max(1) > 0.0
    ang = np.arctan2(rel[..., 1], rel[..., 0])
    lo, hi = ang.min(1), ang.max(1)
    out = np.zeros(len(corners), dtype=bool)
    for i in np.nonzero(ahead)[0]:
        width = max(hi[i] - lo[i], 1e-6)
        for j in np.nonzero(ahead & (types == "vehicle") & (dist < dist[i]))[0]:
            if j != i and (min(hi[i], hi[j]) - max(lo[i], lo[j])) / width >= cover:
                out[i] = True
                break
    return out


def _corridor(scene, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) lateral distance of each box from the route (0 where it straddles it) and (N,) arc of
    its nearest point along the route from the ego (m; negative behind)."""
    from laviplan.actions import route_offset
    from laviplan.metrics.geometry import polyline_project

    route = scene.route_array
    s0 = float(polyline_project(route, np.zeros((1, 2)))[0])
    lat, arc = np.zeros(len(corners)), np.zeros(len(corners))
    for i, c in enumerate(corners):
        off = np.array([route_offset(route, p) for p in np.vstack([c, c.mean(0)])])
        lat[i] = 0.0 if off.min() < 0.0 < off.max() else float(np.abs(off).min())
        arc[i] = float(polyline_project(route, c).min()) - s0
    return lat, arc


def _stop_line_ahead(scene) -> float | None:
    """Distance (m) from the ego's front to the nearest stop line ahead, None without one."""
    ds = [float(np.asarray(p)[:, 0].min()) - _front() for p in scene.stop_lines]
    ds = [d for d in ds if d > -1.0]
    return min(ds) if ds else None


def hard_to_perceive(scene) -> list[str]:
    """Why a scene is hard to perceive (``far``, ``hidden``, ``far light``; empty: it is not),
    from its facts only (the stratum of the data card, fixed before measuring): the nearest object
    in the ego's corridor ahead (a vehicle or static box within 2.5 m of the route, a pedestrian
    within 6 m, up to 48 m ahead) lies beyond 20 m (12 m for a pedestrian), or a nearer vehicle
    hides it; or the route has a traffic light whose stop line lies beyond 15 m."""
    why = []
    corners = _boxes_now(scene)
    if len(corners):
        dist = _distances(corners)
        lat, arc = _corridor(scene, corners)
        ped = scene.agent_types == "pedestrian"
        inside = (lat <= np.where(ped, HARD_CORRIDOR_PED, HARD_CORRIDOR)) & (arc > 0.0) & (dist <= VIEW_AHEAD)
        if inside.any():
            i = int(np.argmin(np.where(inside, dist, np.inf)))
            if dist[i] > (HARD_FAR_PED if ped[i] else HARD_FAR):
                why.append("far")
            if _hidden(corners, dist, scene.agent_types, 0.5)[i]:
                why.append("hidden")
    d = _stop_line_ahead(scene)
    if scene.traffic_lights and d is not None and d > HARD_LIGHT:
        why.append("far light")
    return why


def _role(agent_id: str) -> str:
    """synth-bev's agent role, the id's prefix (``lead_3`` -> ``lead``); '' for other ids."""
    head, _, tail = agent_id.rpartition("_")
    return head if head and tail.isalnum() else ""


def _see(d: float, rng_pair: tuple[float, float]) -> float:
    lo, hi = rng_pair
    return float(np.clip((hi - d) / max(hi - lo, 1e-9), 0.0, 1.0))


def perceive(scene, seed: int = 0, camera: Perception | None = None) -> dict[str, Any]:
    """The scene as the perceived teacher sees it at t = 0, from its present and past only: the
    agents it sees (each with the velocity it judges), the light and the stop line it reads, and
    every error it makes, each with its cause (``out_of_range``, ``occluded``, ``speed_misjudged``,
    ``light_misread``, ``stop_line_missed``) and the object. Deterministic in ``(seed, token)``;
    the draws do not depend on the other scenes."""
    import hashlib

    from laviplan.data.scenes import present_velocities, red_lanes

    cam = camera or Perception()
    rng = np.random.default_rng([int(seed), int(hashlib.sha256(scene.token.encode()).hexdigest()[:12], 16)])
    corners = _boxes_now(scene)
    dist = _distances(corners)
    types = scene.agent_types
    hidden = _hidden(corners, dist, types, cam.occlusion_cover) if len(corners) else np.zeros(0, bool)
    vel = present_velocities(scene)
    seen, errors = [], []
    for i, a in enumerate(scene.agents):
        u, z = rng.random(), rng.standard_normal()
        rng_pair = {"pedestrian": cam.pedestrian_range, "static": cam.static_range}.get(a.type, cam.vehicle_range)
        x = float(scene.agent_poses[i, 0, 0])
        if x > _front() - 1.0:  # ahead or beside the ego: the camera's field
            if hidden[i]:
                errors.append({"cause": "occluded", "object": a.id, "distance": round(float(dist[i]), 1)})
                continue
            if u >= _see(float(dist[i]), rng_pair):
                errors.append({"cause": "out_of_range", "object": a.id, "distance": round(float(dist[i]), 1)})
                continue
        v = vel[i]
        speed = float(np.hypot(*v))
        judged = max(0.0, speed + z * (cam.speed_noise[0] + cam.speed_noise[1] * float(dist[i])))
        if a.type == "static":
            judged = 0.0  # work-zone objects are known to stand
        if abs(judged - speed) >= cam.speed_error:
            errors.append({"cause": "speed_misjudged", "object": a.id, "speed": round(speed, 1),
                           "judged": round(judged, 1)})
        h = math.atan2(v[1], v[0]) if speed > 0.1 else float(scene.agent_poses[i, 0, 2])
        seen.append({"id": a.id, "type": a.type, "length": a.length, "width": a.width, "role": _role(a.id),
                     "pose": scene.agent_poses[i, 0].copy(), "velocity": judged * np.array([math.cos(h), math.sin(h)])})
    red = None
    d_line = _stop_line_ahead(scene)
    u_light, u_line = rng.random(), rng.random()
    if scene.traffic_lights:
        truth = bool(red_lanes(scene, 0.0))
        red = truth
        d = d_line if d_line is not None else 0.0
        lo, per_m, top = cam.light_misread
        if u_light < min(top, max(0.0, (d - lo) * per_m)):
            red = not truth
            errors.append({"cause": "light_misread", "object": "light", "distance": round(d, 1),
                           "state": "red" if truth else "green", "read": "red" if red else "green"})
    line = d_line
    if d_line is not None:
        lo, hi, top = cam.stop_line_edge
        if u_line < top * float(np.clip((d_line - lo) / (hi - lo), 0.0, 1.0)):
            line = None
            errors.append({"cause": "stop_line_missed", "object": "stop line", "distance": round(d_line, 1)})
    return {"agents": seen, "red": red, "stop_line": line, "errors": errors}


def _resampled(route: np.ndarray, step: float = 0.5):
    from laviplan.data.synth.bev import Path2D

    seg = np.hypot(*np.diff(route, axis=0).T)
    keep = np.append(True, seg > 1e-9)
    route = route[keep]
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    s = np.arange(0.0, cum[-1] + 1e-9, step)
    return Path2D(np.stack([np.interp(s, cum, route[:, 0]), np.interp(s, cum, route[:, 1])], 1))


def _neighbour_side(scene, route) -> int:
    """+1 when an on-route lane of the ego's direction lies one lane to the left of the route at
    the ego, else -1 when one lies to the right, else 0 (the side a blocked lane is passed on)."""
    from laviplan.actions import route_offset
    from laviplan.metrics.geometry import polyline_distance

    sides = set()
    for lane in scene.lanes:
        if lane.on_route is False or lane.kind == "lane_connector":
            continue
        line = np.asarray(lane.centerline)
        if float(polyline_distance(line, np.zeros((1, 2)))[0]) > 6.0:
            continue
        i = int(np.argmin(np.hypot(*line.T)))
        j = min(i + 1, len(line) - 1)
        if j == i:
            continue
        if abs(math.atan2(*(line[j] - line[i])[::-1])) > math.pi / 4:
            continue  # another direction
        off = route_offset(route, line[i])
        if abs(abs(off) - 3.5) < 1.0:
            sides.add(1 if off > 0 else -1)
    return 1 if 1 in sides else -1 if -1 in sides else 0


def typical_driver():
    """The driver the teacher has in mind: synth-bev's human driver (:class:`laviplan.data.synth.bev.Driver`)
    at the middle of every range it is drawn from, centred in its lane (no drift, no sway). It
    knows how people drive, not how this scene's driver does."""
    from laviplan.data.synth.bev import DRIVER_RANGES, Driver

    mid = {k: (lo + hi) / 2 for k, (lo, hi) in DRIVER_RANGES.items()}
    return Driver(**(mid | {"lane_bias": 0.0, "sway": 0.0, "sway_phase": 0.0}))


def perceived_plan(scene, seen: dict[str, Any]) -> dict[str, Any]:
    """What the teacher would drive from what it perceives: synth-bev's human driver model with
    :func:`typical_driver`'s parameters (car following along the route towards its preferred share
    of the speed limit, following what it sees at the velocity it judges, stopping at a red
    light's stop line it sees, passing a work zone in its lane in the free lane beside it), read as
    a motion primitive against the route. Returns the primitive, its end speed and the lane change
    (``left`` / ``right`` / None)."""
    from laviplan.actions import classify_on_route, format_action
    from laviplan.data.scenes import N_AGENT_POSES
    from laviplan.data.synth.bev.expert import (
        _human_drive,
        _lane_blend,
        _lane_change_length,
        _obstacles,
        _with_stop_line,
    )
    from laviplan.data.synth.bev.paths import _odometry, _shift

    route = scene.route_array
    base = _resampled(route)
    t = np.arange(N_AGENT_POSES) * 0.1
    agents = [SimpleNamespace(type=a["type"], length=a["length"], width=a["width"], role=a["role"],
                              poses=np.column_stack([a["pose"][0] + a["velocity"][0] * t,
                                                     a["pose"][1] + a["velocity"][1] * t,
                                                     np.full_like(t, a["pose"][2])]))
              for a in seen["agents"]]
    change = 0
    static = [a for a in agents if a.type == "static"]
    if static:
        s_st, act = _obstacles(base, static)
        if (act[:, 0] & (s_st[:, 0] > _shift(base, 0))).any():
            change = _neighbour_side(scene, route)
    path = base
    v0 = scene.ego.speed
    if change:
        d = typical_driver()
        s = base.cum - _shift(base, 0)
        path = _lane_blend(base, change, s - 1.5 - d.change_delay, _lane_change_length(v0) * d.change_stretch)
    obst_s, obst_act = _obstacles(path, agents)
    if seen["red"] and seen["stop_line"] is not None:
        s_line = _shift(path, 0) + seen["stop_line"] + _front() + 1.0
        obst_s, obst_act = _with_stop_line(obst_s, obst_act, s_line)
    limit = float(scene.speed_limit or max(v0, 8.0))
    s, v, a = _human_drive(path, v0, scene.ego.acceleration[0], limit, typical_driver(), obst_s, obst_act)
    poses = _odometry(path, s, v, a)[5::5, :3]
    action = classify_on_route(poses, route, dt=0.5, v0=v0)
    return {"primitive": format_action(action), "v_end": float((s[-1] - s[-2]) / 0.1),
            "change": {1: "left", -1: "right"}.get(change) if action.direction.value.endswith("change") else None,
            "agents": agents, "path": path}


def perceived_qa(scene, seed: int = 0, camera: Perception | None = None) -> list[tuple[str, str, str, str, list]]:
    """The perceived teacher: ``(question_id, family, question, answer, errors)`` for the questions
    of the template teacher (synth-bev's templates), answered from :func:`perceive` and
    :func:`perceived_plan`, never from the expert or the agents' future. ``errors`` is the
    scene's perception errors (the same list on each of its rows)."""
    from laviplan.data.synth.bev.qa import _qa

    seen = perceive(scene, seed, camera)
    plan = perceived_plan(scene, seen)
    facts: dict[str, Any] = {"kind": "intersection" if scene.intersections else "straight", "box": 0.0, "curve": 0.0,
                             "n_same": 1, "command": scene.command, "v0": scene.ego.speed,
                             "speed_limit": float(scene.speed_limit or 0.0), "v_end": plan["v_end"],
                             "red": seen["red"] if seen["stop_line"] is not None else None}
    if plan["change"]:
        facts["change"] = plan["change"]
    agents = plan["agents"]
    if agents:
        corners = np.stack([a.poses[0, :2] for a in agents])[:, None, :]
        lat, arc = _corridor(scene, corners)
        for a, la, ar in zip(agents, lat, arc):
            half = a.length / 2
            if a.role == "lead" and "lead" not in facts:
                judged = float(np.hypot(*(a.poses[1, :2] - a.poses[0, :2]))) / 0.1
                facts["lead"] = ("stopped" if judged < 0.5 else "moving", max(0.0, ar - half - _front()))
            elif a.role == "pedestrian" and "pedestrian" not in facts and ar > 0:
                facts["pedestrian"] = max(0.0, ar - _front())
            elif a.role in ("cone", "barrier") and la < 2.0 and ar > 0:
                facts["workzone"] = min(facts.get("workzone", np.inf), max(0.0, ar - _front()))
    facts["agents"] = agents
    template = {QUESTION_IDS.get(p.question): p.answer for p in scene.qa or []}
    out = []
    for pair in _qa(facts, plan["primitive"]):
        qid = QUESTION_IDS[pair["question"]]
        if qid == "road_type":  # the map, read as synth-bev's own answer; a scene without one has none
            if qid not in template:
                continue
            pair["answer"] = template[qid]
        out.append((qid, pair["family"], pair["question"], pair["answer"], seen["errors"]))
    return out
