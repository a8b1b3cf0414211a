"""What a GRPO run logs beyond trl's own metrics: the step time split and the reward monitor.

* :class:`StepTimer`: a ``TrainerCallback`` splitting each optimiser step into generation, reward
  and optimisation time (``time/generation``, ``time/reward``, ``time/optimisation``,
  ``time/step``).
* :class:`RewardMonitor`: wraps the reward functions given to trl; logs the reward std *within*
  groups (``reward_group_std``: 0 means no learning signal), the share of groups without spread
  (``reward_zero_spread_groups``) and the share of well-formed
  completions (``completions/well_formed``), both over the completions of *all* processes.

Under ``accelerate launch``, trl (1.20) already reduces its own metrics over the processes: it
gathers every reward before computing the group advantages and the ``rewards/*/mean`` / ``reward``
/ ``reward_std`` logs, and reduces ``kl``, ``entropy`` and the clip ratios with a global masked
mean. Values handed to its ``log_metric`` are only averaged over the processes, so the monitor
gathers the per-completion totals and flags itself and computes its statistics on the whole
generation batch. The ``time/*`` split is rank 0's own.

:func:`reward_health` / :func:`report_reward_health` make the first step loud. At the first GRPO
step (of the VLM trainer and of the diffusion head's loop alike) each reward gets one log line with
its share of None, its share of non-finite values and its within-group std, written to
``metrics.jsonl`` too (``reward_check/<name>/...``); a reward that is None for every row, or
constant across the whole batch, gets a warning (for the first, naming the columns it reads that
the batch lacks). A misconfigured reward thus shows at step 1, not after a wasted run.
"""

from __future__ import annotations

import difflib
import functools
import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from transformers import TrainerCallback

__all__ = ["StepTimer", "RewardMonitor", "reward_health", "report_reward_health"]

logger = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- step timing


class StepTimer(TrainerCallback):
    """Splits each optimiser step into generation, reward and optimisation time, by public hooks.

    * generation: time inside the policy's ``generate`` (the instance method is wrapped by
      :meth:`attach`; with vLLM generation it stays 0 and is counted under optimisation);
    * reward: time inside the reward functions (and the well-formed check), measured by
      :class:`RewardMonitor`;
    * optimisation: the rest of the step (``on_step_begin`` -> ``on_step_end``): reference and old
      log-probs, forward, backward, optimiser step.

    As a ``TrainerCallback`` it adds ``time/*`` keys to each training log, in place, so the metrics callback after it sees them.
    """

    def __init__(self) -> None:
        self.generation = 0.0
        self.reward = 0.0
        self._t0: float | None = None
        self._window: dict[str, float] = {}
        self._steps = 0
        self.history: list[dict[str, float]] = []

    # -- hooks
    def attach(self, model: Any) -> None:
        """Time ``model.generate`` (an instance attribute wrapping the public method)."""
        original = model.generate

        @functools.wraps(original)
        def timed_generate(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.generation += time.perf_counter() - t0

        model.generate = timed_generate

    def add_reward_time(self, seconds: float) -> None:
        self.reward += seconds

    # -- TrainerCallback interface
    def on_step_begin(self, args, state, control, **kwargs):
        self.generation = self.reward = 0.0
        self._t0 = time.perf_counter()

    def on_step_end(self, args, state, control, **kwargs):
        if self._t0 is None:
            return
        step = time.perf_counter() - self._t0
        split = {
            "time/step": step,
            "time/generation": self.generation,
            "time/reward": self.reward,
            "time/optimisation": max(0.0, step - self.generation - self.reward),
        }
        self.history.append(split)
        for k, v in split.items():
            self._window[k] = self._window.get(k, 0.0) + v
        self._steps += 1
        self._t0 = None

    def on_log(self, args, state, control, logs=None, **kwargs):
        if logs is None or "loss" not in logs or not self._steps:
            return
        averages = {k: round(v / self._steps, 5) for k, v in self._window.items()}
        logs.update(averages)
        if state.log_history and state.log_history[-1].get("step") == state.global_step:
            state.log_history[-1].update(averages)
        self._window, self._steps = {}, 0


# ----------------------------------------------------------------------------- rewards


def _nan(v: Any) -> float:
    return float("nan") if v is None else float(v)


def _gather_across_ranks(values: list[float]) -> list[float]:
    """``values`` of every process, concatenated in rank order (accelerate's ``gather_object``);
    ``values`` itself without a multi-process launch. Every rank must call it, in the same order."""
    import torch.distributed as dist

    if not (dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1):
        return values
    from accelerate.utils import gather_object

    return list(gather_object(list(values)))


class RewardMonitor:
    """Wraps trl reward functions to time them and to log group statistics.

    trl calls the wrapped functions in order on the same batch. After the last one, the monitor
    computes, from the weighted total reward of each completion, the std within each group of
    ``num_generations`` consecutive completions (trl's layout: a prompt's completions are
    adjacent), averaged over groups (``reward_group_std``), and the share of well-formatted
    completions (``completions/well_formed``), and hands both to trl's ``log_metric`` (averaged
    over each logging step like trl's own metrics).
    """

    def __init__(
        self,
        funcs: Sequence[Callable[..., list]],
        weights: Sequence[float],
        num_generations: int,
        well_formed: Callable[..., list] | None = None,
        timer: StepTimer | None = None,
        visits_path: Path | None = None,
    ) -> None:
        if len(funcs) != len(weights):
            raise ValueError("one weight per reward function")
        self.funcs = list(funcs)
        self.weights = [float(w) for w in weights]
        self.num_generations = int(num_generations)
        self.well_formed = well_formed
        self.timer = timer
        self._outputs: list[list[float] | None] = [None] * len(self.funcs)
        self.last: dict[str, float] = {}
        self.health: dict[str, dict[str, float]] | None = None  # the first step's reward check
        self.visits_path = visits_path  # each generation batch's prompt ids (rank 0 appends a line)

    def wrapped(self) -> list[Callable[..., list]]:
        """The reward functions to give trl (same names, so trl logs ``rewards/<name>/mean``)."""
        return [self._wrap(i, f) for i, f in enumerate(self.funcs)]

    def _wrap(self, index: int, func: Callable[..., list]) -> Callable[..., list]:
        @functools.wraps(func)
        def reward(*args, **kwargs):
            t0 = time.perf_counter()
            out = func(*args, **kwargs)
            self._outputs[index] = list(out)
            if index == len(self.funcs) - 1:
                self._finish(kwargs)
            if self.timer is not None:
                self.timer.add_reward_time(time.perf_counter() - t0)
            return out

        return reward

    def _group_stds(self, totals: Sequence[float]) -> list[tuple[float, float]]:
        """``(mean, unbiased std)`` of the total reward in each group of ``num_generations``."""
        g = self.num_generations
        out = []
        for start in range(0, len(totals) - g + 1, g):
            vals = [v for v in totals[start : start + g] if not math.isnan(v)]
            if len(vals) >= 2:
                mean = sum(vals) / len(vals)
                out.append((mean, math.sqrt(sum((v - mean) ** 2 for v in vals) / (len(vals) - 1))))
        return out

    def group_std(self, totals: Sequence[float]) -> float:
        """Mean over groups of the (unbiased, like trl) std of the total reward within a group."""
        stds = [sd for _, sd in self._group_stds(totals)]
        return sum(stds) / len(stds) if stds else float("nan")

    def zero_spread_share(self, totals: Sequence[float], tol: float = 1e-6) -> float:
        """Share of groups whose total reward does not vary (std at most ``tol`` x max(1, |mean|)):
        groups with no learning signal, counted alike whatever the group size or trl's
        ``multi_objective_aggregation`` (trl's own ``frac_reward_zero_std`` is computed on the
        aggregated advantages' inputs, which differ between the two, and in float32).

        >>> RewardMonitor([], [], 2).zero_spread_share([1.0, 1.0, 0.0, 1.0])
        0.5
        """
        groups = self._group_stds(totals)
        return sum(sd <= tol * max(1.0, abs(m)) for m, sd in groups) / len(groups) if groups else float("nan")

    def _finish(self, kwargs: dict[str, Any]) -> None:
        if self.health is None:
            self._check_first_step(kwargs)
        outs = [[_nan(v) for v in o] for o in self._outputs if o is not None]
        n = len(outs[0]) if outs else 0
        totals = []
        for j in range(n):
            vals = [(w, o[j]) for w, o in zip(self.weights, outs)]
            if all(math.isnan(v) for _, v in vals):
                totals.append(float("nan"))
            else:
                totals.append(sum(w * v for w, v in vals if not math.isnan(v)))
        # Under a multi-process launch each rank scores its own completions: gather them (in rank
        # order, which is trl's layout, so a prompt's completions stay adjacent) and compute the
        # statistics over the whole generation batch, as trl does for its reward means.
        gathered = _gather_across_ranks(totals)
        stats = {"reward_group_std": self.group_std(gathered), "reward_zero_spread_groups": self.zero_spread_share(gathered)}
        if self.well_formed is not None:
            flags = [1.0 if f is not None and f > 0 else 0.0 for f in self.well_formed(**kwargs)]
            flags = _gather_across_ranks(flags)
            stats["completions/well_formed"] = sum(flags) / max(1, len(flags))
        self.last = stats
        self._record_visits(kwargs)
        log_metric = kwargs.get("log_metric")
        if callable(log_metric):
            for k, v in stats.items():
                if not math.isnan(v):
                    log_metric(k, v)
        self._outputs = [None] * len(self.funcs)

    def _record_visits(self, kwargs: dict[str, Any]) -> None:
        """Append this generation batch's prompt ids (one per group, every rank's, in trl's order)
        and the optimiser step it was generated at to ``visits_path``: what the equal-budget
        supervised control trains on (``data.visits``)."""
        if self.visits_path is None or kwargs.get("id") is None:
            return
        ids = _gather_across_ranks([str(i) for i in list(kwargs["id"])[:: self.num_generations]])
        import torch.distributed as dist

        if dist.is_available() and dist.is_initialized() and dist.get_rank() != 0:
            return
        state = kwargs.get("trainer_state")
        step = int(getattr(state, "global_step", -1)) if state is not None else -1
        with open(self.visits_path, "a") as f:
            f.write(json.dumps({"step": step, "ids": ids}) + "\n")
            f.flush()

    def _check_first_step(self, kwargs: dict[str, Any]) -> None:
        from laviplan.rewards.columns import TRL_ARGUMENTS, columns_read

        columns = sorted(k for k in kwargs if k not in TRL_ARGUMENTS)
        outputs, hints = {}, {}
        for func, out in zip(self.funcs, self._outputs):
            name = getattr(func, "__name__", "reward")
            outputs[name] = out or []
            missing = [c for c in columns_read(func) if c not in kwargs]
            if missing:
                guesses = {c: difflib.get_close_matches(c, columns, n=1) for c in missing}
                hints[name] = "; ".join(
                    f"it reads column '{c}', which the batch lacks" + (f" (did you mean '{g[0]}'?)" if g else "")
                    for c, g in guesses.items()
                ) + f"; batch columns: {', '.join(columns)}"
        self.health = report_reward_health(outputs, self.num_generations, hints=hints, log_metric=kwargs.get("log_metric"))


def reward_health(values: Sequence[Any], group_size: int) -> dict[str, float]:
    """``none_share``, ``nonfinite_share``, ``group_std`` (mean within-group std of the scored
    values; NaN if no group has two) and ``constant`` (1.0 if every scored value in the batch is the
    same, or nothing is scored) of one reward over one batch. Groups are ``group_size`` consecutive
    values.

    >>> reward_health([1.0, 0.0, None, float("nan")], group_size=2)
    {'none_share': 0.25, 'nonfinite_share': 0.25, 'group_std': 0.7071, 'constant': 0.0}
    """
    vals = [None if v is None else float(v) for v in values]
    n = max(1, len(vals))
    finite = [v if v is not None and math.isfinite(v) else None for v in vals]
    stds = []
    for start in range(0, len(finite), max(1, group_size)):
        g = [v for v in finite[start : start + group_size] if v is not None]
        if len(g) >= 2:
            m = sum(g) / len(g)
            stds.append(math.sqrt(sum((v - m) ** 2 for v in g) / (len(g) - 1)))
    scored = [v for v in finite if v is not None]
    return {
        "none_share": round(sum(v is None for v in vals) / n, 4),
        "nonfinite_share": round(sum(v is not None and not math.isfinite(v) for v in vals) / n, 4),
        "group_std": round(sum(stds) / len(stds), 4) if stds else float("nan"),
        "constant": float(len(set(scored)) <= 1),
    }


def report_reward_health(
    outputs: Mapping[str, Sequence[Any]],
    group_size: int,
    hints: Mapping[str, str] | None = None,
    log_metric: Callable[[str, float], None] | None = None,
) -> dict[str, dict[str, float]]:
    """Log one line per reward with :func:`reward_health`, warn on a reward that is None for every
    row or constant across the batch, and pass the numbers to ``log_metric(key, value)`` as
    ``reward_check/<name>/<stat>``. Returns ``{name: stats}``."""
    report = {}
    for name, values in outputs.items():
        h = reward_health(values, group_size)
        report[name] = h
        logger.info("first step, reward %s: None %.0f%%, non-finite %.0f%%, within-group std %s",
                    name, 100 * h["none_share"], 100 * h["nonfinite_share"], h["group_std"])
        hint = (hints or {}).get(name)
        if values and h["none_share"] == 1.0:
            logger.warning("reward %s returned None for every row at the first step (it never applies)%s",
                           name, f": {hint}" if hint else "")
        elif values and h["constant"]:
            logger.warning("reward %s is constant across the whole first batch: it gives no learning signal%s",
                           name, f" ({hint})" if hint else "")
        if callable(log_metric):
            for k, v in h.items():
                if not math.isnan(v):
                    log_metric(f"reward_check/{name}/{k}", v)
    return report

