"""Curricula the user does not have to run by hand: a box that grows, a world that hardens.

From one ``TuneConfig`` :func:`stages` plans a sequence of tuning runs, each starting from
the set the previous one wrote:

* **a box that grows geometrically**: for a box wider than :data:`FIRST_RADIUS`, stages at
  radii ``FIRST_RADIUS * GROWTH^k`` up to the target, each accepted only if its held-out
  check settles at least :data:`GATE` of its states (otherwise the growth stops there and
  the last stage tunes at the target from the last accepted set);
* **a world that hardens**: a scenario with ranged knobs is ramped from half its ranges to
  the whole (:func:`ramped`), after the box has reached its size;
* **a horizon that follows the settling time**: each next stage trains over 1.5 times the
  worst held-out settling time of the stage before (at least the configured horizon, at most
  :data:`MAX_HORIZON`), since a horizon shorter than the settling time sees a flat cost.

The global phase runs in the first stage only; the later ones polish. Every stage keeps its
own checkpoint, and a finished stage leaves its set beside the output
(``FILE.stage<k>.json``), so ``--resume`` skips the stages already done. A single-stage plan
is exactly :func:`tuning.tuner.tune`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

from fxt_jax.analysis.initial_states import Sampling
from fxt_jax.io.files import to_json, write_atomic
from fxt_jax.io.reading import FileFormatError, check_fields, read_json_file
from fxt_jax.params.paramset import ParamError
from fxt_jax.params.schema import from_dict, to_dict
from fxt_jax.sim.scenario import RIG_KNOBS, STRUCTURAL, ScenarioSpec
from tuning.checkpoint import fingerprint
from tuning.config import TuneConfig
from tuning.tuner import TuneResult, tune

FIRST_RADIUS = 3.0  # a box wider than this grows from here
GROWTH = 3.0  # each stage's box is this many times wider
ONE_STAGE_BOX = FIRST_RADIUS * 1.5  # a box up to this half-width is one stage (radii)
GATE = 0.99  # fraction of held-out states a stage must settle to let the box grow on
RAMP = (0.5, 1.0)  # scenario range strengths of the hardening stages
MAX_HORIZON = 10.0  # longest training horizon a stage picks for itself [s]
STAGE_HOLDOUT = 200  # held-out states of an intermediate stage (the last uses the config's)
MAX_STAGE_BYTES = 16 * 2**20  # a stage's record is a few kB


@dataclasses.dataclass(frozen=True)
class Stage:
    """One tuning run of a curriculum: its box half-width (None keeps the config's sampling)
    and its scenario strength (1 = the ranges as given)."""

    radius: float | None
    strength: float = 1.0


def radii(target: float) -> list:
    """FIRST_RADIUS, FIRST_RADIUS * GROWTH, ..., target (just target when it is small)."""
    if target <= ONE_STAGE_BOX:
        return [target]
    out = [FIRST_RADIUS]
    while out[-1] * GROWTH < target:
        out.append(out[-1] * GROWTH)
    if target / out[-1] < 1.5:  # a last step of less than 1.5x is no stage of its own
        out.pop()
    return [*out, target]


def _ranged(spec: ScenarioSpec | None) -> bool:
    return spec is not None and spec.ranged


def stages(cfg: TuneConfig) -> list:
    """The curriculum of ``cfg`` (module docstring); one stage when there is nothing to grow."""
    if not cfg.curriculum:
        return [Stage(None)]
    box = [Stage(None)]
    if cfg.sampling.kind == "box":
        box = [Stage(r) for r in radii(cfg.sampling.r1)]
    if not _ranged(cfg.scenario):
        return box
    return [Stage(s.radius, RAMP[0]) for s in box] + [Stage(box[-1].radius, s) for s in RAMP[1:]]


def _pulled(kind: str, lo: float, hi: float, c: float, strength: float) -> dict:
    """The range [lo, hi] pulled towards c: [c + s (lo - c), c + s (hi - c)], in logarithms
    for a log_uniform one."""
    if kind == "log_uniform":
        return {kind: [c * (lo / c) ** strength, c * (hi / c) ** strength]}
    return {kind: [c + strength * (lo - c), c + strength * (hi - c)]}


def _ramped_rig(knob: str, value, strength: float):
    """A rig knob's ranges (docs/rig.md) pulled towards their mildest end lo (the nominal
    world has no rig); a drawn delay stays as given (whole periods, and its register length
    is the plan's structure)."""
    if isinstance(value, list):
        return [_ramped_rig(knob, entry, strength) for entry in value]
    if knob == "delay" or not isinstance(value, dict):
        return value
    kind, (lo, hi) = next(iter(value.items()))
    return _pulled(kind, lo, hi, lo, strength)


def ramped(spec: ScenarioSpec | None, strength: float, nominal: dict) -> ScenarioSpec | None:
    """``spec`` with every range pulled towards the nominal world: a uniform or scale range
    [lo, hi] around its nominal value c (1 for scale knobs and ``disturbance_scale``, the
    plant's constant in ``nominal`` for a plant-constant knob, lo for a rig's quantization or
    actuator lag, the range's centre otherwise; clipped into the range) becomes
    [c + s (lo - c), c + s (hi - c)]; a log_uniform one the same in logarithms; a drawn delay
    is not ramped. Strength 1 is ``spec`` itself."""
    if spec is None or strength >= 1.0:
        return spec
    knobs = {}
    for knob, value in spec.knobs.items():
        if knob in RIG_KNOBS:
            knobs[knob] = _ramped_rig(knob, value, strength)
            continue
        if not isinstance(value, dict) or knob in STRUCTURAL:
            knobs[knob] = value
            continue
        kind, (lo, hi) = next(iter(value.items()))
        if kind == "scale" or knob == "disturbance_scale":
            c = 1.0
        elif knob in nominal:
            c = float(nominal[knob])
        else:
            c = math.sqrt(lo * hi) if kind == "log_uniform" else 0.5 * (lo + hi)
        knobs[knob] = _pulled(kind, lo, hi, min(max(c, lo), hi), strength)
    return ScenarioSpec(f"{spec.name} at {strength:g}", knobs)


def _stage_config(cfg: TuneConfig, stage: Stage, k: int, last: bool, t1: float, nominal):
    sampling = cfg.sampling if stage.radius is None else Sampling("box", stage.radius)
    sim = cfg.objective.sim
    steps = round(t1 / sim.dt)
    return cfg.replace(
        sampling=sampling,
        scenario=ramped(cfg.scenario, stage.strength, nominal),
        objective=cfg.objective.replace(sim=sim.replace(t1=sim.t0 + steps * sim.dt)),
        population=cfg.population if k == 0 else 0,
        holdout_n=cfg.holdout_n if last else min(cfg.holdout_n, STAGE_HOLDOUT),
    )


def _judged(result: TuneResult) -> dict:
    return result.after if result.after_scenario is None else result.after_scenario


def _next_horizon(result: TuneResult, floor: float) -> float:
    worst = [m["worst_settling_time"] for m in (result.after, result.after_scenario) if m]
    worst = max([w for w in worst if w is not None], default=floor)
    return float(min(MAX_HORIZON, max(floor, math.ceil(3.0 * worst) / 2.0)))


# what a finished stage's file holds (tune_curriculum writes it), each of its JSON kind
STAGE_RECORD = {
    "fingerprint": "object",
    "params": "object",
    "summary": "object",
    "next_horizon": "number",
    "grows": "boolean",
}


def _saved(path: str, stamp: dict):
    """The record a finished stage left at ``path`` (its set parsed, under ``start``), if it
    was written for ``stamp``; None otherwise: a stage file is a cache of a stage's result,
    so one that is missing, truncated or edited means the stage runs again."""
    try:
        record = check_fields(read_json_file(path, MAX_STAGE_BYTES), STAGE_RECORD)
        if record["fingerprint"] != json.loads(to_json(stamp)):
            return None
        check_fields(record["summary"], {"accepted": "boolean"}, field="summary")
        return record | {"start": from_dict(record["params"])}
    except (FileFormatError, ParamError):
        return None


def tune_curriculum(base, cfg: TuneConfig, *, checkpoint_path=None, resume=False, progress=print):
    """Run the curriculum of ``cfg`` from ``base``; returns the last stage's
    :class:`~tuning.tuner.TuneResult` (judged against ``base``) with every stage in
    ``result.stages``."""
    cfg = cfg.resolved(base)
    plan = stages(cfg)
    if len(plan) == 1:
        return tune(base, cfg, checkpoint_path=checkpoint_path, resume=resume, progress=progress)
    floor = cfg.objective.sim.t1
    t1, start, record, result, growing = floor, base, [], None, True
    for k, stage in enumerate(plan):
        last = k == len(plan) - 1
        if not growing and not last:
            continue
        stage_cfg = _stage_config(cfg, stage, k, last, t1, base.plant_constants)
        where = "box " + (f"{stage.radius:g}" if stage.radius else cfg.sampling.kind)
        world = "" if stage_cfg.scenario is None else f", scenario {stage_cfg.scenario.name}"
        progress(f"curriculum stage {k + 1}/{len(plan)}: {where}{world}, training horizon {t1:g} s")
        # a finished stage's set and verdict depend on what comes after its loop too
        after = {k: stage_cfg.record()[k] for k in ("selection", "holdout_n", "holdout")}
        stamp = fingerprint(start, stage_cfg) | {"after_loop": after}
        side = f"{checkpoint_path}.stage{k + 1}.json" if checkpoint_path else None
        saved = _saved(side, stamp) if (resume and side and not last) else None
        if saved is not None:
            progress(f"  stage {k + 1} was finished before: its set is read from {side}")
            if saved["summary"]["accepted"]:  # as when it ran: only an accepted set carries on
                start = saved["start"]
            record.append(saved["summary"])
            t1 = saved["next_horizon"]
            growing = saved["grows"]
            continue
        stage_ckpt = None if checkpoint_path is None else f"{checkpoint_path}.stage{k + 1}"
        result = tune(
            start,
            stage_cfg,
            checkpoint_path=stage_ckpt,
            resume=resume,
            progress=progress,
            reference=base,
        )
        if stage_ckpt and os.path.exists(stage_ckpt):  # done: its set is kept below instead
            os.unlink(stage_ckpt)
        judged = _judged(result)
        fraction = judged["settled"] / judged["count"]
        grows = fraction >= GATE
        summary = {
            "stage": k + 1,
            "radius": stage.radius,
            "scenario": None if stage_cfg.scenario is None else stage_cfg.scenario.as_dict(),
            "training_horizon": t1,
            "settled": judged["settled"],
            "count": judged["count"],
            "worst_settling_time": judged["worst_settling_time"],
            "accepted": grows,
            "global_phase": result.global_phase,
            "selection": result.selection,
            "budget": result.budget,
        }
        record.append(summary)
        if grows or last:
            start = result.params
        if not grows and not last:
            progress(
                f"  stage {k + 1} settles {fraction:.1%} of its held-out states (< {GATE:.0%}): "
                "the growth stops; the last stage tunes at the target from the last accepted set"
            )
        t1 = _next_horizon(result, floor) if grows else t1
        growing = growing and grows
        if side and not last:  # the last stage's result is the run's own output
            write_atomic(
                side,
                to_json(
                    {
                        "fingerprint": stamp,
                        "params": to_dict(result.params),
                        "summary": summary,
                        "next_horizon": t1,
                        "grows": growing,
                    }
                ),
            )
    budget = {
        key: int(sum((s["budget"] or {}).get(key, 0) for s in record if s.get("budget")))
        for key in ("global_phase", "gradient_phase", "selection_phase", "held_out_checks")
    }
    phase = next((s["global_phase"] for s in record if s.get("global_phase")), None)
    return dataclasses.replace(result, stages=record, budget=budget, global_phase=phase)


def stage_files(checkpoint_path: str) -> list:
    """The side files a curriculum leaves next to ``checkpoint_path`` (removed on success)."""
    folder = os.path.dirname(os.path.abspath(checkpoint_path)) or "."
    stem = os.path.basename(checkpoint_path) + ".stage"
    return (
        sorted(os.path.join(folder, f) for f in os.listdir(folder) if f.startswith(stem))
        if os.path.isdir(folder)
        else []
    )
