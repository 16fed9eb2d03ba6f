"""q, v and a task's target of any memory layout: Controller.step copies a strided, read-only or misaligned float64 array into a
C-contiguous one before its compiled kernels see it. Before, such an array made numba compile a specialisation of
every kernel for its layout inside the step (the SOVFI arm's first strided step took ~37 s); the commands were the
same. Checked in a fresh interpreter (a specialisation loaded by another test would hide the compilation): the
count of loaded specialisations of every wbcvfi kernel does not change over the steps, and each command is bit
for bit the command at the same (q, v) given as C-contiguous arrays."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent("""
    import json, sys
    import numba, numpy as np
    sys.path.insert(0, sys.argv[1])
    from cases import first_phase

    def loaded():
        out = {}
        for name, mod in list(sys.modules.items()):
            if name.startswith("wbcvfi"):
                for f in list(vars(mod).values()):
                    if isinstance(f, numba.core.registry.CPUDispatcher):
                        out[f.py_func.__module__ + "." + f.py_func.__qualname__] = len(f.overloads)
        return out

    def layouts(x):
        col = np.zeros((x.size, 3)); col[:, 1] = x  # strided (a column of a C array)
        ro = x.copy(); ro.flags.writeable = False  # read-only
        buf = np.zeros(x.size * 8 + 1, np.uint8)
        mis = np.frombuffer(buf.data, dtype=np.float64, count=x.size, offset=1)  # misaligned (and read-only)
        mis = mis.copy() if mis.flags.aligned else mis
        if not mis.flags.aligned:
            m2 = np.ndarray(x.shape, np.float64, buf.data, offset=1); m2[:] = x; mis = m2
        rev = x[::-1].copy()[::-1]  # negative stride
        return {"strided": col[:, 1], "read-only": ro, "misaligned": mis, "reversed": rev}

    results = {}
    for path, case in (("experiments/sovfi_dynamic_obstacle.yaml", "static_assumption"),
                       ("experiments/cup_on_table_velocity.yaml", "cqp")):
        cfg, scene, ctrl, mode, plant = first_phase(path, case)
        s = plant.state
        v0 = s.v if mode == "torque" else None
        ctrl.warm_up(s.q, v0, s.t)
        ref = ctrl.step(s.q, v0, s.t).copy()
        before = loaded()
        same, flags = {}, {}
        for name, qq in layouts(s.q).items():
            vv = None if v0 is None else layouts(v0)[name]
            flags[name] = [bool(qq.flags.carray), None if vv is None else bool(vv.flags.carray)]
            assert np.array_equal(qq, s.q)
            u = ctrl.step(qq, vv, s.t)
            same[name] = bool(np.array_equal(u, ref))
        task, target = ctrl.task, ctrl.task.target.copy()
        for name, tt in layouts(target).items():  # the task's target of every layout (Task.__setattr__)
            task.target = tt
            flags["target " + name] = [bool(tt.flags.carray), bool(task.target.flags.carray)]
            same["target " + name] = bool(np.array_equal(ctrl.step(s.q, v0, s.t), ref))
        mine = target.copy()
        task.target = mine  # a C-contiguous float64 target stays the caller's array
        shared = task.target is mine and np.shares_memory(task.target, mine)
        mine[:] = target + 0.01
        moved = not np.array_equal(ctrl.step(s.q, v0, s.t), ref)
        task.target = target.tolist()
        same["target list"] = bool(np.array_equal(ctrl.step(s.q, v0, s.t), ref))
        after = loaded()
        grew = {k: n - before.get(k, 0) for k, n in after.items() if n > before.get(k, 0)}
        results[case] = {"same": same, "grew": grew, "flags": flags, "shared": shared, "moved": moved,
                          "target_size": int(target.size)}
    print(json.dumps(results))
""")


def test_steps_with_strided_read_only_and_misaligned_q_v_and_targets_compile_nothing():
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(root / "tests")], capture_output=True, text=True,
                         timeout=600, cwd=root)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    for case, r in res.items():
        for name, (given, used) in r["flags"].items():
            if name.startswith("target"):  # (the task holds a C-contiguous copy; numpy calls a strided (1,) contiguous)
                assert used and (not given or r["target_size"] == 1), (case, name)
            else:
                assert not given and (used is None or not used), (case, name)
        assert r["shared"] and r["moved"], case
        assert r["grew"] == {}, (case, r["grew"])  # no kernel specialised for another layout inside a step
        assert all(r["same"].values()), (case, r["same"])


def test_row_program_converts_or_refuses_its_inputs():
    """RowProgram.jets / checked_jets (public): a list, an int array, a strided or read-only q give the jets of the
    float64 C-contiguous q (no specialisation of the row kernel for them); a q or v of the wrong shape raises
    ShapeError instead of being read past its end."""
    import numpy as np
    import pytest

    from wbcvfi.errors import ShapeError
    from wbcvfi.kinematics import Kinematics
    from wbcvfi.robots import load_robot
    from wbcvfi.vfi.compiled import RowProgram
    from wbcvfi.vfi.compiled_table import row_jets_table

    robot = load_robot("ur5")
    prog = RowProgram(Kinematics(robot.model)).add_point_coordinates("tool0", None, name="p")
    q = np.linspace(-0.5, 0.7, robot.model.nq)
    v = np.linspace(0.3, -0.2, robot.model.nv)
    ref, ref_v = prog.jets(q).copy(), prog.checked_jets(q, v).copy()
    loaded = len(row_jets_table.overloads)
    col = np.zeros((q.size, 2))
    col[:, 0] = q
    ro = q.copy()
    ro.flags.writeable = False
    for qq in (q.tolist(), col[:, 0], ro, q[::-1].copy()[::-1]):
        assert np.array_equal(prog.jets(qq), ref)
        assert np.array_equal(prog.checked_jets(qq, v.tolist()), ref_v)
    assert len(row_jets_table.overloads) == loaded
    with pytest.raises(ShapeError, match=r"q must have shape \(6,\)"):
        prog.jets(q[:3])
    with pytest.raises(ShapeError, match=r"v must have shape \(6,\)"):
        prog.checked_jets(q, v[:2])
    ints = np.arange(robot.model.nq)
    assert np.array_equal(prog.jets(ints), prog.jets(ints.astype(float)))
