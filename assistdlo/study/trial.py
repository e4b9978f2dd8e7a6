"""One in-silico trial: layout, simulated participant, perception, the runner, the log and its outcome.

:func:`run_trial` drives the online :class:`~assistdlo.online.runner.Runner`
through its public API (``on_tick``, ``trial``, ``stop``), in simulated time,
recording with :class:`~assistdlo.online.record.SessionRecorder` (so a trial is
an ordinary online session log: ``/trial/meta``, ``/trial/events``, frames,
inputs, commands, modes). Per tick it reads the simulator's ground truth:

* success: the rope's top-down projection has **zero crossings**
  (:func:`~assistdlo.study.layout.count_crossings`) for ``insilico.success_hold_s``;
  the ``success`` event is stamped when that state began (the TCT's end);
* failure: the time limit (``study.time_limit_s``) passes with crossings left,
  or a ``safety_stop`` happens (the paper's trials had none to succeed);
* disturbance: during each grasp's approach (from the move's start to the
  gripper closing), the largest displacement of a rope point farther than
  ``insilico.neighbourhood_m`` (horizontally) from the aimed grasp point,
  relative to where it lay when the move began ("funnel, not magnet").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assistdlo.errors import InputError
from assistdlo.online.trial import HeldJudge
from assistdlo.params import Params, load_params

__all__ = ["CrossingJudge", "Disturbance", "TrialResult", "run_trial"]


class CrossingJudge(HeldJudge):
    """Success once the rope has been crossing-free for ``hold_s``; stamped when that began."""

    def update(self, t: float, crossing_free: bool) -> float | None:
        return self.update_state(t, crossing_free)


class Disturbance:
    """Per grasp approach: max displacement (m) of rope points outside the aim's neighbourhood."""

    def __init__(self, neighbourhood_m: float) -> None:
        self.r = float(neighbourhood_m)
        self.per_grasp: list[float] = []
        self._move = 0
        self._open = False
        self._far: np.ndarray | None = None      # (M,) indices of the points outside the neighbourhood
        self._far_ref: np.ndarray | None = None  # (M, 3) where they lay when the move began
        self._max = 0.0

    def update(self, move_id: int, aim: np.ndarray | None, rope: np.ndarray | None) -> None:
        """One tick; ``rope`` (N, 3) m is needed only during an approach (``aim`` not None)."""
        if aim is None:
            self._close()
            return
        if rope is None:
            raise InputError("Disturbance.update: the rope is needed while an approach is on (aim given)")
        if move_id != self._move:
            self._close()
            self._move = move_id
            self._open = True
            self._far = np.flatnonzero(np.linalg.norm(rope[:, :2] - aim[:2], axis=1) > self.r)
            self._far_ref = rope[self._far]
            self._max = 0.0
        if self._open and len(self._far):
            d = np.linalg.norm(rope[self._far] - self._far_ref, axis=1)
            self._max = max(self._max, float(d.max()))

    def _close(self) -> None:
        if self._open:
            self.per_grasp.append(self._max)
        self._open = False


@dataclass
class TrialResult:
    """What one simulated trial did (a manifest row's simulator columns)."""

    name: str
    success: bool
    tct_s: float | None
    crossings_start: int
    crossings_end: int
    safety_stops: int
    moves: int
    disturbance_max_m: float
    disturbance_mean_m: float
    grasps: int
    dropped: bool
    sim_s: float
    wall_s: float
    cpu_s: float = 0.0  # this process's CPU time for the trial (wall time on a shared machine says little)
    events: list[tuple[float, str]] = field(default_factory=list)
    commands: list[Any] = field(default_factory=list)  # only with keep_commands

    def row(self) -> dict[str, Any]:
        return {"success_sim": self.success, "tct_sim_s": "" if self.tct_s is None else round(self.tct_s, 6),
                "crossings_start": self.crossings_start, "crossings_end": self.crossings_end,
                "safety_stops_sim": self.safety_stops, "moves": self.moves,
                "disturbance_max_m": round(self.disturbance_max_m, 6),
                "disturbance_mean_m": round(self.disturbance_mean_m, 6), "grasps": self.grasps, "dropped": self.dropped,
                "sim_s": round(self.sim_s, 3), "wall_s": round(self.wall_s, 3), "cpu_s": round(self.cpu_s, 3)}


def _build(spec: dict, params: Params) -> tuple[Any, Any, Any]:
    """Simulator with the start layout, the operator and the frame source of one trial."""
    from assistdlo.assist.modes import make_mode
    from assistdlo.online.sim import MujocoSim
    from assistdlo.study.layout import layout_points
    from assistdlo.study.operator import UntangleOperator
    from assistdlo.study.oracle import OracleCamera
    from assistdlo.study.skill import Skill, mode_family, skill_in_mode

    ins = params.insilico
    oracle = spec["perception"] == "oracle"
    sim = MujocoSim(params, spec["rope"], "straight", render=not oracle,
                    finger_contact=ins.finger_contact, memory_tau_s=ins.memory_tau_s,
                    grasp_on_axis=True)
    sp = sim.spec
    centre = np.array([params.online.sim_rope_centre_x_m, params.online.sim_rope_centre_y_m])
    pts = layout_points(sp.n_segments, sp.length_m, sim.rope_radius_m(), centre,
                        int(spec["layout_seed"]), int(spec["crossings"]))
    pts[:, 2] += sp.table_height_m
    sim.set_layout(pts)
    sim.settle(1.0)
    skill = skill_in_mode(Skill(**spec["skill"]), mode_family(make_mode(spec["mode"], "left", params)), ins)
    r = sim.rope_radius_m()
    op = UntangleOperator.from_params(params, skill, lambda: (sim.rope_polyline(), r),
                          {a: sim.ee_pose(a).position for a in ("left", "right")}, seed=int(spec["operator_seed"]))
    source = OracleCamera.from_params(sim, params, seed=int(spec["operator_seed"]) + 1) if oracle else None
    return sim, op, source


def run_trial(spec: dict, out_dir: str | Path, *, keep_commands: bool = False) -> TrialResult:
    """Simulate and record one trial of a design (:func:`assistdlo.study.design.trial_specs`).

    Parameters
    ----------
    spec : dict
        The trial (name, participant, expertise, rope, mode, trial, order, seeds,
        crossings, skill, perception, time_limit_s, overrides).
    out_dir : path
        The log goes to ``out_dir/<name>.mcap`` (plus ``<name>.prompts.json``).
    keep_commands : bool
        Keep every command sent (tests: replay parity).
    """
    from assistdlo.assist.modes import mode_class
    from assistdlo.online.record import SessionRecorder
    from assistdlo.online.runner import Runner, make_core
    from assistdlo.online.session import prompted_segmenters
    from assistdlo.online.simrobot import SimRobot
    from assistdlo.online.trial import TrialEvents
    from assistdlo.study.layout import count_crossings

    wall0, cpu0 = time.perf_counter(), time.process_time()
    params = load_params(overrides=spec.get("overrides") or {})
    limit = float(spec["time_limit_s"])
    sim, op, source = _build(spec, params)
    r = sim.rope_radius_m()
    c0 = count_crossings(sim.rope_polyline(), r)
    robot = SimRobot(params, sim=sim, operators=op.views(), frame_source=source, cameras=("left", "right"))
    meta = {k: spec[k] for k in ("participant", "expertise", "rope", "mode", "trial", "order")}
    meta.update(perception=spec["perception"], layout_seed=spec["layout_seed"], crossings_start=c0,
                simulated=True)
    trial = TrialEvents(meta)
    judge = CrossingJudge(params.insilico.success_hold_s)
    dist = Disturbance(params.insilico.neighbourhood_m)
    out = Path(out_dir)
    commands: list = []
    state = {"crossings": c0, "t": 0.0, "tick": 0, "dropped": False}
    table = params.workspace.table_height_m
    judge_every = max(1, round(params.control.control_rate_hz / params.insilico.judge_rate_hz))
    recorder = None
    try:
        prompts = robot.reference_prompts(("left", "right"))
        core = make_core(params, spec["mode"], segmenters=prompted_segmenters(prompts, params))
        # simulated time: nothing to keep off the control loop, so the log is written in this thread
        recorder = SessionRecorder(out / f"{spec['name']}.mcap", depth_scale_m=params.sim.depth_scale_m,
                                   prompts=prompts, threaded=False)

        def hook(runner: Any, t: float, cmds: dict) -> None:
            if keep_commands:
                commands.extend(cmds[a] for a in sorted(cmds))
            aim = op.aim
            rope = sim.rope_polyline() if aim is not None else None  # the rope is read when it is needed
            dist.update(op.move_id, aim, rope)
            state["t"] = t
            tr = runner.trial
            if not tr.open:
                if tr.events and tr.events[-1][1] in ("success", "failure"):
                    runner.stop("trial over")
                return
            state["tick"] += 1
            if (state["tick"] - 1) % judge_every and t < limit - 1e-9:
                return  # the judge counts crossings at insilico.judge_rate_hz (the end state: below)
            if rope is None:
                rope = sim.rope_polyline()
            n = count_crossings(rope, r)
            state["crossings"] = n  # the count the judge decided on: the trial's end state
            if float(rope[:, 2].min()) < table - params.insilico.dropped_below_m:
                state["dropped"] = True  # the rope fell off the table: the trial fails, as a person's would
                tr.request("failure")
                return
            since = judge.update(t, n == 0)
            if since is not None:
                tr.request("success", stamp=since)
            elif any(name == "safety_stop" for _, name in tr.events):
                tr.request("failure")
            elif t >= limit - 1e-9 and not judge.streak:
                tr.request("failure")

        reads_rope = mode_class(spec["mode"]).uses_rope  # a class attribute: no second mode object
        perceive = None if reads_rope or params.insilico.perceive_unread else ()  # () : record frames only
        runner = Runner(robot, params, spec["mode"], core=core, recorder=recorder, on_tick=hook, trial=trial,
                        perceive=perceive)
    except BaseException as err:
        robot.close()
        if recorder is not None:
            recorder.abort(err)
        raise
    stats = runner.run(limit + params.insilico.success_hold_s + 0.5, handle_signals=False)
    dist.update(op.move_id, None, sim.rope_polyline())
    events = list(trial.events)
    success = any(n == "success" for _, n in events)
    tct = next((t for t, n in events if n == "success"), None)
    return TrialResult(
        name=spec["name"], success=success, tct_s=tct, crossings_start=c0, crossings_end=state["crossings"],
        safety_stops=sum(n == "safety_stop" for _, n in events), moves=op.moves,
        disturbance_max_m=max(dist.per_grasp, default=0.0),
        disturbance_mean_m=float(np.mean(dist.per_grasp)) if dist.per_grasp else 0.0,
        grasps=len(dist.per_grasp), dropped=state["dropped"], sim_s=stats.ticks / params.control.control_rate_hz,
        wall_s=time.perf_counter() - wall0, cpu_s=time.process_time() - cpu0, events=events, commands=commands)
