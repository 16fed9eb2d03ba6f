"""The catalogue subcommands ``wbcvfi robots`` and ``wbcvfi info ROBOT``, and the text helpers the command line
shares (tables, limit values, ``-o KEY=VALUE`` robot options)."""

from __future__ import annotations

import argparse
import ast
from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.errors import WbcvfiError

Subparsers = Any  # argparse._SubParsersAction (private type)
_UNBOUNDED = 1e300  # |limit| beyond this: unbounded


# ------------------------------------------------------------------------------------ helpers
def _parse_option(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> (key, value); VALUE is a Python literal when it parses as one."""
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        value = raw
    return key, value


def _fmt(values: np.ndarray | float) -> str:
    """Compact text for a limit value or vector (``inf`` where unbounded)."""
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    arr = np.where(arr > _UNBOUNDED, np.inf, np.where(arr < -_UNBOUNDED, -np.inf, arr))
    if np.all(np.isinf(arr)):
        return "unbounded"
    text = [f"{x:.4g}" for x in arr]
    return text[0] if len(text) == 1 else "[" + ", ".join(text) + "]"


def _table(rows: Sequence[Sequence[str]], header: Sequence[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip() for r in [header, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join("  " + line for line in lines)


def _load_robot_with_options(name: str, options: dict[str, Any]) -> Any:
    """``load_robot(name, **options)``; a rejected option value (``-o n=-1``) becomes a clear error."""
    from wbcvfi.robots import load_robot

    try:
        return load_robot(name, **options)
    except WbcvfiError:
        raise
    except (ValueError, TypeError) as exc:
        raise WbcvfiError(f"robot {name!r}: invalid option ({', '.join(f'-o {k}={v!r}' for k, v in options.items())}): "
                          f"{exc}") from None

# --------------------------------------------------------------------------- wbcvfi robots
def register_robots(subparsers: Subparsers) -> None:
    """``wbcvfi robots``: the catalogue with sizes."""
    parser = subparsers.add_parser("robots", help="list the robot catalogue with DOF")
    parser.set_defaults(handler=cmd_robots)


def cmd_robots(args: argparse.Namespace) -> int:
    """Print the catalogue: name, nq, nv, constraints, DOF, description."""
    from wbcvfi.robots import catalogue

    rows = [(name, str(e.nq), str(e.nv), str(e.n_constraints), str(e.dof), e.description)
            for name, e in catalogue().items()]
    print("Robots (load with wbcvfi.robots.load_robot(NAME); details: wbcvfi info NAME)")
    print(_table(rows, ("name", "nq", "nv", "constraints", "DOF", "description")))
    return 0


# ----------------------------------------------------------------------------- wbcvfi info
def register_info(subparsers: Subparsers) -> None:
    """``wbcvfi info ROBOT``: joints, limits, frames, geometry."""
    parser = subparsers.add_parser("info", help="joints with limits, frames, collision geometry of a robot")
    parser.add_argument("robot", help="catalogue name (see `wbcvfi robots`)")
    parser.add_argument("-o", "--option", action="append", type=_parse_option, default=[], metavar="KEY=VALUE",
                        help="robot option, e.g. -o n=10 for the chain (repeatable)")
    parser.add_argument("--frames", nargs="?", const="*", metavar="FILTER",
                        help="each frame's pose at q0: position [m] and its x/y/z axes in the world frame; "
                        "FILTER: a glob (tool*) or a substring (gripper), case-insensitive")
    parser.add_argument("--pairs", nargs="?", const="*", metavar="FILTER",
                        help="list the active collision pairs (FILTER as for --frames, on either geometry)")
    parser.add_argument("--count", type=_count, default=50, metavar="N",
                        help="list at most N frames / pairs with --frames / --pairs (default %(default)s; 0: all)")
    parser.set_defaults(handler=cmd_info)


def _count(text: str) -> int:
    """argparse type: an integer >= 0 (0: no limit)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0 (0: all), got {value}")
    return value


def _matches(pattern: str, *names: str) -> bool:
    """Case-insensitive glob (when ``pattern`` has * ? [) or substring match of any of ``names``."""
    import fnmatch

    p = pattern.lower()
    if any(ch in p for ch in "*?["):
        return any(fnmatch.fnmatchcase(n.lower(), p) for n in names)
    return any(p in n.lower() for n in names)


def _listed(kind: str, rows: list[tuple[str, ...]], names: list[str], pattern: str, count: int,
            header: Sequence[str]) -> str:
    """Table of the rows matching ``pattern`` (at most ``count``), or a "did you mean" line."""
    from wbcvfi.errors import close_matches

    if not rows:
        close = close_matches(pattern.strip("*?"), names)
        return f"  no {kind} matches {pattern!r}" + (f"; did you mean {', '.join(close)}?" if close else "")
    more = len(rows) - count if count > 0 else 0
    text = _table(rows[:count] if more > 0 else rows, header)
    return text + (f"\n  ... {more} more (narrow the filter or use --count 0)" if more > 0 else "")


def cmd_info(args: argparse.Namespace) -> int:
    """Print a robot's summary, joints with limits, key frames, frames and collision geometry."""
    robot = _load_robot_with_options(args.robot, dict(args.option))
    model = robot.model
    print(f"{robot.name}: {robot.description}")
    print(f"  source: {robot.source}")
    print(f"  nq = {robot.nq}, nv = {robot.nv}, velocity constraints = {robot.n_constraints}, DOF = {robot.dof}")
    print(f"  q0 = {_fmt(robot.q0)}")

    print(f"\nJoints ({len(robot.joint_names)} movable; limits: position rad|m, velocity rad/s|m/s, effort N m|N)")
    rows = []
    for name in robot.joint_names:
        j = model.joints[robot.joint_id(name)]
        qs, vs = slice(j.idx_q, j.idx_q + j.nq), slice(j.idx_v, j.idx_v + j.nv)
        rows.append((name, j.shortname().replace("JointModel", ""), str(j.idx_q), str(j.idx_v),
                     _fmt(robot.lower[qs]), _fmt(robot.upper[qs]), _fmt(robot.velocity_limit[vs]),
                     _fmt(robot.effort_limit[vs])))
    print(_table(rows, ("joint", "type", "idx_q", "idx_v", "lower", "upper", "velocity", "effort")))

    print("\nKey frames")
    print(_table([(role, frame) for role, frame in robot.key_frames.items()], ("role", "frame")))

    print(f"\nFrames ({model.nframes})" + ("; their poses at q0: --frames [FILTER]" if args.frames is None else ""))
    rows = [(f.name, str(f.type).split(".")[-1], model.names[f.parentJoint]) for f in model.frames]
    if args.frames is None:
        print(_table(rows, ("frame", "type", "parent joint")))
    else:
        import pinocchio as pin

        data = model.createData()
        pin.framesForwardKinematics(model, data, robot.q0)
        vec = lambda a: "[" + ", ".join(f"{x:+.3f}".replace("-0.000", "+0.000") for x in a) + "]"  # noqa: E731
        posed = [(*row, vec(data.oMf[i].translation), *(vec(data.oMf[i].rotation[:, k]) for k in range(3)))
                 for i, row in enumerate(rows) if _matches(args.frames, row[0])]
        print("  pose at q0 in the world frame (position [m]; x, y, z: the frame's unit axes)"
              + (f"; filter {args.frames!r}: {len(posed)} frame(s)" if args.frames != "*" else ""))
        print(_listed("frame", posed, [r[0] for r in rows], args.frames, args.count,
                      ("frame", "type", "parent joint", "position", "x axis", "y axis", "z axis")))

    geoms = robot.collision_model.geometryObjects
    print(f"\nCollision geometries ({len(geoms)}; {robot.visual_model.ngeoms} visual)")
    rows = [(g.name, model.frames[g.parentFrame].name, type(g.geometry).__name__) for g in geoms]
    print(_table(rows, ("geometry", "parent frame", "shape")))
    pairs = robot.collision_pair_names()
    print(f"\nActive collision pairs: {len(pairs)}" + ("; list them: --pairs [FILTER]" if args.pairs is None else ""))
    if args.pairs is not None:
        chosen = [tuple(p) for p in pairs if _matches(args.pairs, p[0], p[1], f"{p[0]}|{p[1]}", f"{p[1]}|{p[0]}")]
        if args.pairs != "*":
            print(f"  filter {args.pairs!r}: {len(chosen)} pair(s)")
        print(_listed("pair", chosen, [g.name for g in geoms], args.pairs, args.count, ("geometry A", "geometry B")))
    return 0

