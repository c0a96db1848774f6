"""A stage's written outputs, read back and checked against their provenance (docs/design.md
§9, *Where outputs go*): :func:`read_stage` (an altered, cut or missing file is an
:class:`~dppt.reproduce.runs.OutputError`), :func:`existing_results` (the outputs of a protocol
wherever they were made, or None), and :class:`StageResults`, whose ``header`` is what a
notebook shows first: who made them, whether this checkout would compute them differently, and
the knobs changed from the profile's values.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import pandas as pd

from dppt.analysis.records import read_json
from dppt.io import REPO_ROOT
from dppt.protocols import make_protocol, protocol_dict
from dppt.reproduce.reading import describe_outputs, matching_provenance
from dppt.reproduce.runs import OutputError, check_outputs


@dataclass
class StageResults:
    """A stage's written outputs, read back: its tables (CSV), provenance and figures' folder."""

    stage: str
    out: Path
    provenance: dict[str, Any] = field(default_factory=dict)
    ran: bool = False  #: whether :func:`stage_results` ran the stage (else it read the outputs)

    @cached_property
    def tables(self) -> dict[str, pd.DataFrame]:
        """The CSV tables by name: those the provenance lists (checked by :func:`read_stage`),
        or every CSV of outputs written before digests were recorded."""
        listed = self.provenance.get("outputs")
        paths = ([self.out / n for n in listed if n.endswith(".csv")] if listed is not None
                 else self.out.glob("*.csv"))
        return {p.stem: pd.read_csv(p) for p in sorted(paths)}

    @property
    def protocol(self) -> dict[str, Any]:
        return self.provenance.get("protocol", {})

    @cached_property
    def banner(self) -> str:
        """Who made these outputs and whether this checkout or machine would compute them
        differently, with the commands that regenerate them
        (:func:`dppt.reproduce.reading.describe_outputs`; Markdown)."""
        return describe_outputs(self.out, self.ran)

    @cached_property
    def summary(self) -> str:
        """The profile, the trials and the compute they took, where the tables are, and the
        knobs changed from the profile's values (Markdown)."""
        where = self.out.resolve()
        where = where.relative_to(REPO_ROOT) if where.is_relative_to(REPO_ROOT) else where
        profile = self.provenance["profile"]
        sweep = self.provenance["sweep"]
        values = protocol_dict(make_protocol(self.stage, profile))
        changed = [f"`{k} = {v}`" for k, v in self.protocol.items() if values.get(k) != v]
        return (f"Profile **{profile}**: {sweep['trials']} trial(s) "
                f"({sweep['compute_seconds']:.0f} s of compute in all); tables and figures in "
                f"`{where}`. Knobs changed from the profile's values: "
                f"{', '.join(changed) if changed else 'none'}.")

    @property
    def header(self) -> str:
        """What a stage's notebook shows first: the :attr:`banner`, then the :attr:`summary`."""
        return f"{self.banner}\n\n{self.summary}"


def read_stage(name: str, out: str | Path) -> StageResults:
    """The outputs a stage wrote under ``out``, checked (:func:`check_outputs`).

    Raises ValueError if there are none, :class:`OutputError` naming a file that is missing,
    incomplete or altered. Outputs written before digests were recorded (no ``outputs`` in
    their provenance) are read with a RuntimeWarning that they cannot be checked.
    """
    out = Path(out)
    provenance = read_json(out / "provenance.json")
    if provenance is None or provenance.get("stage", name) != name:
        raise ValueError(f"no {name} outputs in {out} (no provenance.json of that stage)")
    if "outputs" in provenance:
        check_outputs(out, provenance)
    else:
        warnings.warn(f"{out / 'provenance.json'} lists no output digests (written before "
                      "they were recorded): its tables are read unchecked", RuntimeWarning,
                      stacklevel=2)
    return StageResults(name, out, provenance)


def existing_results(name: str, protocol: Any, out: str | Path) -> StageResults | None:
    """The outputs in ``out`` of stage ``name`` for ``protocol``, read and checked, whatever
    made them (:func:`dppt.reproduce.reading.matching_provenance`); None when there are none,
    or (with a RuntimeWarning naming the file) when they are cut or altered: then the caller
    runs the stage, which writes them again. ``--reuse-outputs`` reads through this."""
    if matching_provenance(name, protocol, out) is None:
        return None
    try:
        return read_stage(name, out)
    except OutputError as err:
        warnings.warn(f"running {name} again: {err}", RuntimeWarning, stacklevel=2)
        return None
