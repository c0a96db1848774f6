"""Reading the results: the paper's claims, the tables beside the paper's, and a reproduction
compared with the reference (docs/design.md §8, *Claims table*; §11, *Verification*).

* :mod:`dppt.analysis.claims` — each claim of the paper with a verdict on the measured
  intervals (``results/claims.csv``).
* :mod:`dppt.analysis.tables` — the result tables beside the paper's values (the README, the
  docs and the index show them).
* :mod:`dppt.analysis.verify` — ``dppt verify``: a reproduction against the committed
  reference, cell by cell, and its report; it reads the two sides
  (:mod:`~dppt.analysis.sides`) and their cells (:mod:`~dppt.analysis.cells`) and compares
  them (:mod:`~dppt.analysis.compare`).
* :mod:`dppt.analysis.agreement` — the results against the paper's printed numbers, cell by
  cell (``results/paper_agreement.csv``, ``dppt verify --reference paper``).
* :mod:`dppt.analysis.unstated` — the setup choices the paper leaves unstated, each with the
  paper's sentence, today's value read from its knob, and its plausible range.
* :mod:`dppt.analysis.records` — the JSON records and paths the outputs carry.

It reads the files the stages wrote and imports nothing of :mod:`dppt.reproduce`, which runs
the stages and calls it.
"""
