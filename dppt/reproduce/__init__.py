"""One-command reproduction: resumable sweeps, parameterised notebooks, HTML reports (issue 8).

* :mod:`dppt.reproduce.sweep` — independent trials cached one file each, run in-process, with
  joblib (loky) or on Ray; a re-run or a killed run resumes from the finished trials.
* :mod:`dppt.reproduce.stages` — the four stages (behaviour, perception, reaching, robot tasks)
  as trials plus the assembly of their tables and figures.
* :mod:`dppt.reproduce.runner` — :func:`run_stage` and :func:`reproduce` (``dppt reproduce``).
* :mod:`dppt.reproduce.report` — papermill, HTML export and ``reports/index.html``.
"""

from dppt.reproduce.runner import StageUnavailable, reproduce, run_stage, validate
from dppt.reproduce.stages import STAGES

__all__ = ["STAGES", "StageUnavailable", "reproduce", "run_stage", "validate"]
