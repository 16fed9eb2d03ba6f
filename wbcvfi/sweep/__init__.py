"""Monte-Carlo sweeps of experiments on Dask (``wbcvfi sweep``).

``run(spec, client=None)`` runs a sweep file (or a :class:`SweepSpec`) and returns a DataFrame with
one row per sample and case; see :mod:`wbcvfi.sweep.spec` for the file, :mod:`wbcvfi.sweep.worker`
for the columns, :mod:`wbcvfi.sweep.store` for the results kept on disk and
:mod:`wbcvfi.sweep.report` for report.md.
"""

from wbcvfi.sweep.engine import local_cluster, run
from wbcvfi.sweep.report import derive, summarise, wilson_interval, write_report
from wbcvfi.sweep.spec import Sample, SweepSpec, load_sweep

__all__ = ["Sample", "SweepSpec", "derive", "load_sweep", "local_cluster", "run", "summarise", "wilson_interval",
           "write_report"]
