"""The schedule of one case: a single task for the whole run, or a sequence of phases (Table 6.2).

A phase has its own task, task gain η and damping λ (Table 6.2: η = 0.9 / −0.5 / 1, λ = 0.05 / 0.1 /
0.08), enforced constraints, held equalities and active support contacts. It *succeeds* when the task
error norm drops to ``until_error`` (then the next phase starts from the state reached) and *fails*
after ``max_duration`` without that, or when ``stall`` is given and ||e|| fell by less than its
``tolerance`` over its ``window`` [s] (the robot stopped making progress: the fail event of Fig. 4.13);
either ends the case: the robot could not do that step. A ``goal`` phase is the main task (TT of
Fig. 4.13): reaching it ends the case (task done), failing it moves on to the next phase, so a case
listing [TT, contact, TT, maximise area, TT, relax contact & TT] runs the state machine of Fig. 4.13
(at most four attempts). A phase
without ``until_error`` runs for ``max_duration`` and is then done. An experiment without phases is
one phase with the experiment's task and duration, so single-task runs are unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

__all__ = ["Phase", "Schedule"]


@dataclass
class Phase:
    name: str
    task: Callable[..., Any]
    enforced: set[str]
    equalities: list[int]  # indices into Scene.equalities
    max_duration: float
    until_error: float | None = None
    eta: float | None = None
    damping: float | None = None
    contacts: list[str] = field(default_factory=list)
    stall_window: float | None = None  # [s]
    stall_tolerance: float = 0.0  # least decrease of ||e|| over the window
    goal: bool = False  # the main task (Fig. 4.13's TT): reached ends the case, failed moves on


def _subset(choice: Any, names: list[str], where: str) -> list[str]:
    if choice == "all":
        return list(names)
    if choice == "none":
        return []
    if isinstance(choice, list):
        bad = [c for c in choice if c not in names]
        if bad:
            from wbcvfi.errors import ConfigError

            raise ConfigError(f"{where}: unknown name(s) {bad}; valid choices: {', '.join(names) or '(none)'}")
        return list(choice)
    from wbcvfi.errors import ConfigError

    raise ConfigError(f"{where}: expected all, none or a list of names, got {choice!r}")


class Schedule:
    """Which phase runs now; :meth:`after_step` moves on and records each phase's outcome."""

    def __init__(self, cfg: dict[str, Any], scene: Any) -> None:
        file = cfg.get("source_file", "<config>")
        case_enforced = list(cfg["enforced"])
        self.phased = cfg.get("phase_order") is not None
        if not self.phased:
            self.phases = [Phase("run", scene.task, set(case_enforced), list(range(len(scene.equalities))),
                                 cfg["time"]["duration"])]
        else:
            constraint_names = [c.name for c in scene.constraints]
            self.phases = []
            for name in cfg["phase_order"]:
                p = cfg["phases"][name]
                where = f"{file}: phases.{name}"
                if p["eta"] is not None and cfg["controller"]["type"] != "velocity":
                    from wbcvfi.errors import ConfigError

                    raise ConfigError(f"{where}.eta: a task gain eta is a velocity-controller setting "
                                      f"(controller.type is {cfg['controller']['type']}; use its kp, kd)")
                kept = _subset(p["constraints"], constraint_names, f"{where}.constraints")
                eqs = _subset(p["equalities"], scene.equality_names, f"{where}.equalities")
                self.phases.append(Phase(
                    name, scene.phase_tasks[name], set(kept) & set(case_enforced),
                    [scene.equality_names.index(e) for e in eqs], p["max_duration"], p["until_error"], p["eta"],
                    p["damping"], list(p["contacts"] or []),
                    None if not p.get("stall") else p["stall"]["window"],
                    0.0 if not p.get("stall") else p["stall"]["tolerance"], bool(p.get("goal"))))
                if p["contacts"] and scene.support is None:
                    from wbcvfi.errors import ConfigError

                    raise ConfigError(f"{where}.contacts: needs a top-level 'support' entry")
        self.index, self.t_start = 0, 0.0
        self.outcomes: list[dict[str, Any]] = []
        self._history: list[tuple[float, float]] = []  # (t, ||e||) of the current phase

    @property
    def phase(self) -> Phase:
        return self.phases[self.index]

    def max_steps(self, dt: float) -> int:
        return int(round(sum(p.max_duration for p in self.phases) / dt))

    def begin(self, scene: Any, ctrl: Any) -> None:
        """Apply the current phase's gains and support contacts."""
        p = self.phase
        if scene.support is not None:
            scene.support.activate(p.contacts)
        for i in p.equalities:  # a hold that starts with the phase takes the pose of now
            getattr(scene.equalities[i], "phase_started", lambda: None)()
        target = getattr(ctrl, "inner", ctrl)
        if p.eta is not None:
            target.eta = float(p.eta)
        if p.damping is not None:
            target.damping = float(p.damping)

    def after_step(self, t_next: float, error_norm: float, dt: float) -> tuple[bool, bool]:
        """(keep running, a new phase starts) after a step that ended at ``t_next`` with ``error_norm``."""
        p = self.phase
        elapsed = t_next - self.t_start
        reached = p.until_error is not None and error_norm <= p.until_error
        timeout = elapsed >= p.max_duration - 0.5 * dt
        stalled = False
        if p.stall_window is not None and not reached:
            self._history.append((t_next, error_norm))
            while len(self._history) > 1 and self._history[1][0] <= t_next - p.stall_window + 0.5 * dt:
                self._history.pop(0)  # keep the oldest sample at least a window old
            t_old, e_old = self._history[0]
            stalled = t_next - t_old >= p.stall_window - 0.5 * dt and e_old - error_norm < p.stall_tolerance
        if not (reached or timeout or stalled):
            return True, False
        outcome = "reached" if reached else ("stalled" if stalled else ("done" if p.until_error is None else "failed"))
        self.outcomes.append({"name": p.name, "start": self.t_start, "end": t_next, "outcome": outcome,
                              "task_error_final": float(error_norm)})
        failed = outcome in ("failed", "stalled")
        if (p.goal and not failed) or (failed and not p.goal) or self.index + 1 == len(self.phases):
            return False, False  # the goal reached (task done), or a step failed, or nothing left to try
        self.index += 1
        self.t_start = t_next
        self._history = []
        return True, True

    @property
    def succeeded(self) -> bool:
        """The goal phase was reached (with goal phases), else every phase ran to its end (reached or done)."""
        goals = [o for o, p in zip(self.outcomes, self.phases) if p.goal]
        if any(p.goal for p in self.phases):
            return any(o["outcome"] == "reached" for o in goals)
        return len(self.outcomes) == len(self.phases) and all(o["outcome"] in ("reached", "done") for o in self.outcomes)
