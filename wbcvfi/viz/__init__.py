"""Visualisation: self-contained meshcat replays, live meshcat sessions, matplotlib figures.

- :mod:`wbcvfi.viz.replay`: ``write_replay_html(path, robot, {case: (t, q)}, obstacles=...)``
  (:mod:`wbcvfi.viz.run_files`: ``write_run_replay(RUN_DIR)``): one offline HTML page animating every case.
- :mod:`wbcvfi.viz.live`: ``LiveSession(robot, cases=...)`` (a meshcat server on localhost,
  ``display(q, case)``, ``update_obstacle``, ``close``) and ``view_run(RUN_DIR, speed=, loop=)``.
- :mod:`wbcvfi.viz.figures`: ``plot_timeseries``, ``plot_panels``, ``plot_bars``, ``save_figure``.
- :mod:`wbcvfi.viz.meshcat_scene`: the scene tree both viewers share, environment-object specs.

Names are imported lazily, so ``import wbcvfi.viz.figures`` does not load meshcat or Pinocchio.
Cases are coloured by position with :data:`CASE_COLORS` everywhere (plots and 3D scenes).
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

# meshcat 0.3.2 imports zmq.eventloop.ioloop, deprecated since pyzmq 17 (harmless, not ours to fix)
warnings.filterwarnings("ignore", message="zmq.eventloop.ioloop is deprecated", category=DeprecationWarning)

#: Case colours shared by figures and 3D scenes, by case order: matplotlib's "tab10" cycle without its
#: red, which replays keep for links and obstacles in contact (a red-tinted case would read as touching).
CASE_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b",
               "#17becf", "#7f7f7f", "#bcbd22", "#e377c2")


def case_color(index: int) -> str:
    """Hex colour (``"#rrggbb"``) of the ``index``-th case."""
    return CASE_COLORS[index % len(CASE_COLORS)]


_EXPORTS = {
    "replay": ["ReplayInfo", "replay_html", "write_replay_html"],
    "run_files": ["RunData", "load_run", "write_run_replay"],
    "live": ["LiveSession", "MeshcatServerError", "PlaybackStats", "play", "view_run"],
    "figures": ["Panel", "case_colors", "new_figure", "plot_bars", "plot_panels", "plot_timeseries",
                "save_figure"],
    "meshcat_scene": ["EnvObject", "env_object", "pose_matrix"],
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = ["CASE_COLORS", "case_color", *_WHERE]


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"wbcvfi.viz.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'wbcvfi.viz' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
