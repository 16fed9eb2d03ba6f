"""After ``Controller.warm_up`` a control loop loads no compiled kernel: every numba specialization a step can
need (the braking path, the coal results reader, ...) is loaded at warm-up, not in a timed step, where loading
one from numba's cache took 10-30 ms (issue #8: no step over 5 ms).

Checked in a fresh interpreter (a kernel already loaded by another test would hide a late load): the count of
loaded specializations of every wbcvfi kernel before and after each step of the run (the logging between the
steps may load its own), on
sovfi_dynamic_obstacle sovfi (coal rows against a translating ball, run first), bimanual_cdts cqp (coal rows, CDTS)
and multicontact_table_torque task_only (a 34-DOF humanoid that brakes at its 182nd step)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import json, sys
    import numba
    from wbcvfi.benchmarks.runner import experiments_dir
    from wbcvfi.engine.controller import Controller
    from wbcvfi.runner import run_case
    from wbcvfi.runner.config import expand_cases, load_experiment

    def loaded():
        out = {}
        for name, mod in list(sys.modules.items()):
            if name.startswith("wbcvfi"):
                for attr, f in list(vars(mod).items()):
                    if isinstance(f, numba.core.registry.CPUDispatcher):
                        out[f.py_func.__module__ + "." + f.py_func.__qualname__] = len(f.overloads)
        return out

    in_steps, warm = {}, [False]
    warm_up, step = Controller.warm_up, Controller.step

    def warmed(self, *args, **kwargs):
        warm[0] = True
        try:
            return warm_up(self, *args, **kwargs)
        finally:
            warm[0] = False

    def timed(self, *args, **kwargs):  # the loads inside the steps after warm-up (logging outside them)
        if warm[0]:
            return step(self, *args, **kwargs)
        before = loaded()
        try:
            return step(self, *args, **kwargs)
        finally:
            for k, n in loaded().items():
                if n > before.get(k, 0):
                    in_steps[k] = in_steps.get(k, 0) + n - before.get(k, 0)

    Controller.warm_up, Controller.step = warmed, timed
    late = {}
    for experiment, case, duration in (("sovfi_dynamic_obstacle", "sovfi", 0.5), ("bimanual_cdts", "cqp", 1.0),
                                       ("multicontact_table_torque", "task_only", 2.0)):
        path = experiments_dir() / f"{experiment}.yaml"
        cfg = expand_cases(load_experiment(path), file=str(path))[case]
        cfg["time"]["duration"] = duration
        in_steps.clear()
        result = run_case(cfg, progress=None)
        late[experiment] = dict(in_steps)
        late[experiment + ":braking"] = int(result.metrics["safety_braking_steps"])
    print(json.dumps(late))
""")


@pytest.mark.slow
def test_no_kernel_is_loaded_after_warm_up():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    late = json.loads(out.stdout.strip().splitlines()[-1])
    assert late["sovfi_dynamic_obstacle"] == {}, late  # (a translating ball: its compiled placement, first case run)
    assert late["bimanual_cdts"] == {}, late
    assert late["multicontact_table_torque"] == {}, late
    assert late["multicontact_table_torque:braking"] > 0  # the braking path ran in the loop
