"""A shipped experiment's case as the runner sets it up, for tests that step its controller themselves."""

from __future__ import annotations

from typing import Any


def first_phase(path: str, case: str) -> tuple[dict[str, Any], Any, Any, str, Any]:
    """(cfg, scene, controller, mode, plant) of ``case`` in the experiment file ``path``: the controller at its first
    phase (task, enforced constraints, equalities), the plant (velocity or torque) at the scene's q0."""
    from wbcvfi.runner import config, loop, phases, scene as scn
    from wbcvfi.sim import TorquePlant, VelocityPlant

    cfg = config.expand_cases(config.load_experiment(path), file=path)[case]
    scene = scn.build_scene(cfg)
    ctrl, mode = loop._controller(cfg, scene)
    sch = phases.Schedule(cfg, scene)
    sch.begin(scene, ctrl)
    ctrl.set_task(sch.phase.task)
    ctrl.enforced, ctrl.active_equalities = sch.phase.enforced, sch.phase.equalities
    plant = (VelocityPlant if mode == "velocity" else TorquePlant)(scene.robot, scene.q0, dt=cfg["time"]["dt"])
    return cfg, scene, ctrl, mode, plant
