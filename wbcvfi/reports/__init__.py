"""Reports of the DQGP dynamics: accuracy vs RNEA (§6.3.1), validation against a simulator
(§6.3.2, Table 6.4) and the cost model (§5.5, Tables 5.2-5.4). Each writes DIR/report.md,
DIR/report.json and its figures."""

__all__ = ["run_accuracy", "run_validate_sim", "run_cost"]


def __getattr__(name: str):  # lazy: importing wbcvfi.reports does not load matplotlib or models
    if name == "run_accuracy":
        from wbcvfi.reports.accuracy import run_accuracy
        return run_accuracy
    if name == "run_validate_sim":
        from wbcvfi.reports.validate_sim import run_validate_sim
        return run_validate_sim
    if name == "run_cost":
        from wbcvfi.reports.cost import run_cost
        return run_cost
    raise AttributeError(name)
