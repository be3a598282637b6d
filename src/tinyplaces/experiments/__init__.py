"""The paper's experiments: the protocol of Table 1 (computing) and the report (rendering).

    run_protocol(tiny, labels, cells)  -> results dict (+ image arrays)
    render_report(results, artifacts, out_dir) -> report.md, results.json, figures
    reproduce.reproduce(...)            -> both, on the simulated world, COLD or a folder
    filter_spread(filters)              -> how localized each first-layer feature is
"""

from tinyplaces.experiments.alphabet import (
    filter_spread,
    locality_summary,
    random_filter_spread,
    uniform_spread,
)
from tinyplaces.experiments.protocol import cold_cells, folder_cells, run_protocol
from tinyplaces.experiments.report import PAPER, render_report, write_results

__all__ = ["PAPER", "cold_cells", "filter_spread", "folder_cells", "locality_summary",
           "random_filter_spread", "render_report", "run_protocol", "uniform_spread",
           "write_results"]
