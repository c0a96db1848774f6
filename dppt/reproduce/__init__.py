"""One-command reproduction: protocols → resumable trial sweeps → tables, notebooks, reports.

* :mod:`dppt.reproduce.sweep` — independent trials cached one file each, run in-process, with
  joblib (loky) or on Ray; a re-run or a killed run resumes from the finished trials.
* :mod:`dppt.reproduce.stages` — the seven stages (behaviour, perception, reaching, robot
  tasks, regimes, draws, behaviour study), one module each named after its notebook: a
  protocol's trials and the assembly of their tables and figures.
* :mod:`dppt.reproduce.runner` — :func:`run_stage` (one protocol → its tables, the one path)
  and :func:`reproduce` (every stage, then the reports).
* :mod:`dppt.reproduce.runs` — where outputs go (``results/`` or ``runs/``), the runs listed.
* :mod:`dppt.reproduce.reading` — the reading rule (outputs of the protocol asked are read,
  whatever made them) and the banner naming what made them.
* :mod:`dppt.reproduce.outputs` — a stage's outputs read back and checked, and the header a
  notebook shows first.
* :mod:`dppt.reproduce.notebooks` — notebook parameters, papermill and the HTML export.
* :mod:`dppt.reproduce.report` — the index (``reports/index.html``).
* :mod:`dppt.reproduce.readme` — the README's tables, generated from the committed results.

The claims' verdicts, the tables beside the paper's and ``dppt verify`` read the outputs:
:mod:`dppt.analysis`, the layer below.
"""

from dppt.reproduce.outputs import StageResults, existing_results, read_stage
from dppt.reproduce.reading import describe_outputs
from dppt.reproduce.runner import (
    StageUnavailable,
    notebook_stage,
    reproduce,
    run_stage,
    stage_results,
    validate,
)
from dppt.reproduce.runs import OutputError, check_outputs, default_out, list_runs
from dppt.reproduce.stages import STAGES

__all__ = ["STAGES", "OutputError", "StageResults", "StageUnavailable", "check_outputs",
           "default_out", "describe_outputs", "existing_results", "list_runs", "notebook_stage",
           "read_stage", "reproduce", "run_stage", "stage_results", "validate"]
