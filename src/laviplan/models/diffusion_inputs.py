"""The diffusion head's inputs: BEV scenes -> tensors (raster, ego status, command, advice).

:class:`SceneTensors` renders N scenes once (:func:`scene_raster`) and hands out condition
batches for :class:`~laviplan.models.diffusion.DiffusionPlanner`; :func:`scene_advice` is a scene's
expert primitive, the advice the head is pretrained with (a label: ``from_scenes`` uses it only when
asked for ``advice="expert"``, for training rows and the oracle row); :func:`load_scenes` reads a scene file
or a synth-bev folder.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from laviplan.models.diffusion import COMMANDS, NO_ADVICE

__all__ = ["SceneTensors", "load_scenes", "scene_advice", "scene_raster", "RASTER_METERS", "MOTION_LOOKAHEAD",
           "EXPERT_ADVICE", "EGO_FEATURES"]

def _get(scene: Any, name: str, default: Any = None) -> Any:
    if isinstance(scene, dict):
        return scene.get(name, default)
    if hasattr(scene, name):
        return getattr(scene, name)
    extra = getattr(scene, "model_extra", None) or {}
    return extra.get(name, default)


def load_scenes(path: str | os.PathLike, split: str | None = None, key: str = "scenes") -> list[Any]:
    """Scenes from a JSONL file or a folder holding ``scenes.jsonl``, optionally one ``split`` only.

    Errors are :class:`laviplan.config.ConfigError` naming ``key`` (the config key or CLI option).
    """
    from laviplan.config import ConfigError
    from laviplan.data.scenes import read_scenes

    p = Path(path)
    if p.is_dir():
        p = p / "scenes.jsonl"
    if not p.is_file():
        raise ConfigError(f"{key}: scenes file not found: {p}")
    scenes = list(read_scenes(p))
    if split is not None:
        scenes = [sc for sc in scenes if _get(sc, "split") == split]
    return scenes


def scene_advice(scene: Any):
    """The expert primitive of a scene, a label (:func:`laviplan.data.scenes.expert_action`): the
    advice of training rows and of the oracle row only, never of a system's input."""
    from laviplan.data.scenes import expert_action

    return expert_action(scene)


def _as_array(x: Any):
    import numpy as np

    return np.asarray(x, dtype=np.float64)


#: The ego status columns of ``SceneTensors.ego`` (the DiT's ``ego_dim``).
EGO_FEATURES = ("vx", "vy", "ax", "ay", "speed_limit")
#: ``SceneTensors.from_scenes(..., advice=EXPERT_ADVICE)``: the expert's primitive, a label.
EXPERT_ADVICE = "expert"
#: Side of the BEV raster in metres (as synth-bev's PNGs: 48 m ahead, 16 m behind).
RASTER_METERS = 64.0
#: Look-ahead of the agents' motion channel (s).
MOTION_LOOKAHEAD = 1.0


def scene_raster(scene: Any, size: int, meters: float = RASTER_METERS):
    """The model's BEV input: a (size, size, 3) uint8 raster of the scene's present and past.

    Red and green as :func:`laviplan.data.raster.render_bev` (agents at t=0, red lights; drivable
    area, intersections, lanes, stop lines, route); blue: every agent moved ``MOTION_LOOKAHEAD`` s
    ahead at its present velocity, measured from its history
    (:func:`laviplan.data.scenes.present_velocities`; an agent without history stays in place), so
    the encoder sees motion without any future pose. (render_bev's blue ego box and trails are
    replaced.)
    """
    import cv2
    import numpy as np

    from laviplan.data.raster import render_bev, world_to_pixels
    from laviplan.data.scenes import present_velocities
    from laviplan.metrics.geometry import box_corners

    img = np.array(render_bev(scene, size=size, meters=meters), dtype=np.uint8, copy=True)
    motion = np.zeros((size, size), np.uint8)
    if scene.agents:
        ahead = np.asarray(scene.agent_poses, dtype=np.float64)[:, 0].copy()
        ahead[:, :2] += present_velocities(scene) * MOTION_LOOKAHEAD
        half = np.asarray(scene.agent_sizes, dtype=np.float64) / 2
        corners = box_corners(ahead, half[:, 0], half[:, 1])
        for c in corners:
            pts = np.round(world_to_pixels(c, size, meters) * 4).astype(np.int32)
            cv2.fillPoly(motion, [pts], 255, lineType=cv2.LINE_AA, shift=2)
    img[..., 2] = motion
    return img


@dataclass
class SceneTensors:
    """Model inputs of N scenes, built once: raster (N, C, S, S) uint8, ego (N, 5) (``EGO_FEATURES``:
    the present state measured from the past, and the map's speed limit, 0 where none), command (N,),
    advice (N,) action indices, expert trajectory (N, H, 3), plus ``tokens`` and ``actions``."""

    raster: torch.Tensor
    ego: torch.Tensor
    command: torch.Tensor
    advice: torch.Tensor
    trajectory: torch.Tensor
    tokens: list[str]
    actions: list[Any]

    def __len__(self) -> int:
        return len(self.tokens)

    def condition(self, idx, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(idx, dtype=torch.long)
        return {
            "raster": self.raster[idx].to(device).float() / 255.0,
            "ego": self.ego[idx].to(device),
            "command": self.command[idx].to(device),
            "advice": self.advice[idx].to(device),
        }

    def batch(self, idx, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
        out = self.condition(idx, device)
        out["trajectory"] = self.trajectory[torch.as_tensor(idx, dtype=torch.long)].to(device)
        return out

    def with_advice(self, actions: list[Any]) -> "SceneTensors":
        """The same scenes with other advice (Actions; None = no advice)."""
        if len(actions) != len(self):
            raise ValueError(f"need {len(self)} advice entries, got {len(actions)}")
        idx = torch.tensor([NO_ADVICE if a is None else a.index for a in actions], dtype=torch.long)
        return SceneTensors(self.raster, self.ego, self.command, idx, self.trajectory, self.tokens, list(actions))

    @classmethod
    def from_scenes(cls, scenes: list[Any], raster_size: int, advice: list[Any] | str | None = None) -> "SceneTensors":
        """Render and collect model inputs. ``advice``: one Action (or None) per scene; None (the
        default) is no advice for any scene; ``"expert"`` is each scene's expert primitive
        (:func:`scene_advice`), a label, for training rows and the oracle row only."""
        import numpy as np

        if not scenes:
            raise ValueError("no scenes")
        if isinstance(advice, str):
            if advice != EXPERT_ADVICE:
                raise ValueError(f"advice must be a list of Actions, None or '{EXPERT_ADVICE}', got '{advice}'")
            actions = [scene_advice(sc) for sc in scenes]
        else:
            actions = list(advice) if advice is not None else [None] * len(scenes)
            if len(actions) != len(scenes):
                raise ValueError(f"need {len(scenes)} advice entries, got {len(actions)}")
        rasters, egos, cmds, trajs = [], [], [], []
        for sc in scenes:
            rasters.append(scene_raster(sc, raster_size).transpose(2, 0, 1))
            ego = _get(sc, "ego")
            limit = _get(sc, "speed_limit")
            egos.append([*_get(ego, "velocity")[:2], *_get(ego, "acceleration")[:2], 0.0 if limit is None else limit])
            cmd = _get(sc, "command", "unknown")
            cmd = getattr(cmd, "value", cmd)
            cmds.append(COMMANDS.index(cmd) if cmd in COMMANDS else COMMANDS.index("unknown"))
            trajs.append(_as_array(_get(sc, "expert")))
        return cls(
            raster=torch.from_numpy(np.stack(rasters)),
            ego=torch.tensor(egos, dtype=torch.float32),
            command=torch.tensor(cmds, dtype=torch.long),
            advice=torch.tensor([NO_ADVICE if a is None else a.index for a in actions], dtype=torch.long),
            trajectory=torch.from_numpy(np.stack(trajs)).float(),
            tokens=[str(_get(sc, "token")) for sc in scenes],
            actions=actions,
        )
