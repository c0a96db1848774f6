"""The paper's reaching claims (Sec. IV-B; docs/design.md §8, *Claims table*): TRPO learns
fastest, Table I's TRPO row, and what the behaviour layer buys, each a fixed rule on the
measured intervals documented in its ``claim_*`` function.
"""

from __future__ import annotations

import pandas as pd

from dppt.analysis.evidence import (
    PAPER_TABLE1,
    STUDY_REFERENCE,
    TABLE1_TOLERANCE,
    Sources,
    _above,
    _cell,
    _ci,
    _difference,
    _n,
    _row,
    _signed,
    _verdict,
    _where,
)
from dppt.protocols import REWARD_TYPES
from dppt.stats import t_interval


def claim_trpo_fastest(src: Sources) -> dict[str, str]:
    """Sec. IV-B, the reaching learning curves (the paper's Fig. 6): TRPO learns
    fastest of TRPO, REPS, CEM and VPG.

    Rule, on ``reaching/curves.csv``, faithful variant: per reward type, an algorithm's area is
    its mean ``mean_reward`` over iterations, per trial. The part holds if the t interval of
    TRPO's area minus the best other algorithm's, paired by trial, lies above 0, fails if below,
    else is inconclusive (:func:`_verdict` combines the parts); ``not measured`` without the
    file, TRPO or a second algorithm.
    """
    claim = "TRPO learns fastest of the four algorithms"
    curves = src.read("reaching", "curves.csv")
    if curves is None:
        return _row(claim, "not measured", "none measured (no reaching/curves.csv)", [])
    faithful = curves[curves.variant == "faithful"]
    area = faithful.groupby(["reward_type", "algorithm"]).mean_reward.mean()
    parts, notes = [], []
    for reward in REWARD_TYPES:
        if reward not in area.index.get_level_values(0):
            continue
        scores = area[reward].sort_values(ascending=False)
        if "trpo" not in scores or len(scores) < 2:
            continue
        best = scores.drop("trpo").index[0]
        panel = faithful[faithful.reward_type == reward]
        diff = _difference(panel, {"algorithm": best}, {"algorithm": "trpo"},
                           "mean_reward", "trial")
        if diff is None:
            continue
        parts.append((f"reward {reward}", _above(diff[1], diff[2], 0.0)))
        notes.append(f"{reward}: TRPO minus {best.upper()} {_signed(diff[0])} {_ci(*diff[1:])}")
    if not parts:
        return _row(claim, "not measured", "none measured (no TRPO and second algorithm)",
                    [src.evidence("reaching", "curves.csv")])
    verdict = _verdict(s for _, s in parts)
    return _row(claim, verdict, f"{_where(verdict, parts)} (faithful variant, mean reward over "
                f"the curve; {'; '.join(notes)})",
                [src.evidence("reaching", "curves.csv"),
                 src.evidence("reaching", "fig6_reaching_curves.png")])


def claim_table1_trpo(src: Sources) -> dict[str, str]:
    """Sec. IV-B, Table I: faithful TRPO with the continuous reward reaches 0.57 on the training
    and 0.55 on novel targets.

    Rule, on ``reaching/table1.csv`` (faithful TRPO, trained and scored with the continuous
    reward): a target set holds if its t interval lies above the paper's value minus 0.05,
    fails if below it, else is inconclusive. Both hold: ``reproduced``. Otherwise
    ``in some regimes`` if, on novel targets, a (training targets, KL step) cell of
    ``regimes/reaching.csv``, a behaviour model of ``behavior_study/models.csv`` or a reaching
    factor cell of ``behavior_study/factors_summary.csv`` holds (the best is named), else
    ``not reproduced`` if a target set fails, ``inconclusive`` if none does. The behaviour
    study's strongest predictor (``behavior_study/correlations.csv``) is quoted beside it.
    """
    claim = "Table I: TRPO reaches 0.57 / 0.55 (training / novel, continuous)"
    table = src.read("reaching", "table1.csv")
    rows = None if table is None else table[
        (table.algorithm == "trpo") & (table.variant == "faithful")
        & (table.reward_type == "continuous") & (table.eval_reward == "continuous")]
    if rows is None or rows.empty:
        return _row(claim, "not measured", "none measured (no faithful TRPO in Table I)", [])
    parts, notes = [], []
    for targets in ("training", "novel"):
        hit = _cell(rows, targets=targets)
        if hit is None:
            continue
        paper = PAPER_TABLE1[targets] if pd.isna(hit.paper) else float(hit.paper)
        parts.append((targets, _above(hit.ci_low, hit.ci_high, paper - TABLE1_TOLERANCE)))
        notes.append(f"{targets} {_n(hit.mean_reward)} {_ci(hit.ci_low, hit.ci_high)} "
                     f"vs {_n(paper)}")
    evidence = [src.evidence("reaching", "table1.csv", rows.index)]
    ours = "paper protocol: " + ", ".join(notes)
    states = [s for _, s in parts]  # both values are the claim: one failing fails it
    verdict = ("reproduced" if states == ["holds"] * 2 else "not reproduced"
               if "fails" in states else "inconclusive")
    if verdict == "reproduced":
        return _row(claim, verdict, f"all measured ({ours})", evidence)
    cells = _table1_regimes(src, evidence)
    if not cells:
        return _row(claim, verdict, f"{_where(verdict, parts)} ({ours}; regime map and "
                    "behaviour study not measured)", evidence)
    threshold = PAPER_TABLE1["novel"] - TABLE1_TOLERANCE
    good = sorted((v[0], k) for k, v in cells.items() if _above(v[1], v[2], threshold)
                  == "holds")
    study = _study_predictor(src, evidence)
    if not good:
        best = max(cells, key=lambda k: cells[k][0])
        mean, low, high = cells[best]
        return _row(claim, verdict, f"{_where(verdict, parts)} ({ours}; none of {len(cells)} "
                    f"regime cells, behaviour models and reaching factors above "
                    f"{_n(threshold)}; best: {best}, novel {_n(mean)} {_ci(low, high)}{study})",
                    evidence)
    best = good[-1][1]
    mean, low, high = cells[best]
    return _row(claim, "in some regimes",
                f"{best}: novel {_n(mean)} {_ci(low, high)} ({len(good)} of {len(cells)} "
                f"cells above {_n(threshold)}; {ours}{study})", evidence)


def _table1_regimes(src: Sources, evidence: list[str]) -> dict[str, tuple[float, float, float]]:
    """Faithful TRPO's novel-target (continuous) mean and t interval in every setting beyond
    Table I's: the reaching map's cells, the behaviour study's models (today's VAE aside: it
    is Table I) and reaching factor cells, by a label naming it."""
    cells: dict[str, tuple[float, float, float]] = {}
    grid = src.read("regimes", "reaching.csv")
    if grid is not None and not grid.empty:
        evidence.append(src.evidence("regimes", "reaching.csv"))
        cells |= {f"{n} training targets, KL {kl:g}": (frame.novel_continuous.mean(),
                                                        *t_interval(frame.novel_continuous))
                  for (n, kl), frame in grid.groupby(["n_targets", "max_kl"])}
    models = src.read("behavior_study", "models.csv")
    if models is not None and "trpo_continuous" in models:
        evidence.append(src.evidence("behavior_study", "models.csv"))
        cells |= {f"behaviour model {r.model}": (r.trpo_continuous, r.trpo_continuous_low,
                                                 r.trpo_continuous_high)
                  for r in models.itertuples() if r.model != STUDY_REFERENCE}
    factors = src.read("behavior_study", "factors_summary.csv")
    if factors is not None and not factors.empty:
        evidence.append(src.evidence("behavior_study", "factors_summary.csv"))
        cells |= {f"target region area {r.region_area:g}, initial std {r.init_std:g}":
                  (r.novel_reward, r.ci_low, r.ci_high) for r in factors.itertuples()
                  if not (r.region_area == 1 and r.init_std == 1)}
    return cells


def _study_predictor(src: Sources, evidence: list[str]) -> str:
    """``; strongest predictor across the behaviour models: <measure>, rho ... [..]`` (with
    whether it survives the Bonferroni correction over the measures), or ``""``."""
    table = src.read("behavior_study", "correlations.csv")
    if table is None or table.empty:
        return ""
    rows = table[(table.search == "trpo") & table.spearman.notna()]
    if rows.empty:
        return ""
    top = rows.loc[rows.spearman.abs().idxmax()]
    evidence.append(src.evidence("behavior_study", "correlations.csv"))
    survives = "survives" if bool(top.excludes_zero_adjusted) else "does not survive"
    return (f"; strongest predictor across {int(top.n_models)} behaviour models: "
            f"{top.measure}, Spearman {_signed(top.spearman)} {_ci(top.ci_low, top.ci_high)} "
            f"({survives} Bonferroni over {len(rows)} measures)")


def claim_behaviour_layer(src: Sources) -> dict[str, str]:
    """Sec. III-B and IV-B: the behaviour layer is what makes learning data-efficient (the paper
    argues it, never shows it).

    Rule, on ``reaching/evaluation.csv``, novel targets, continuous reward: faithful TRPO over
    the decoder's 5-D latent space against the ``no_behavior`` variant (the same TRPO over the
    140-D trajectory space, same budget). ``reproduced`` if the t interval of their difference,
    paired by trial, lies above 0, ``not reproduced`` if below, else ``inconclusive``; ``not
    measured`` without both.
    """
    claim = "The behaviour layer is what makes learning data-efficient"
    evaluation = src.read("reaching", "evaluation.csv")
    if evaluation is None:
        return _row(claim, "not measured", "none measured (no reaching/evaluation.csv)", [])
    rows = evaluation[(evaluation.algorithm == "trpo") & (evaluation.targets == "novel")
                      & (evaluation.reward_type == "continuous")
                      & (evaluation.eval_reward == "continuous")]
    diff = _difference(rows, {"variant": "no_behavior"}, {"variant": "faithful"},
                       "mean_reward", "trial")
    if diff is None:
        return _row(claim, "not measured", "none measured (no faithful and no_behavior TRPO "
                    "rows)", [src.evidence("reaching", "evaluation.csv")])
    verdict = _verdict([_above(diff[1], diff[2], 0.0)])
    means = rows.groupby("variant").mean_reward.mean()
    protocol = src.config("reaching")
    budget = (f", {protocol['n_iterations']} x {protocol['n_episodes']} episodes"
              if {"n_iterations", "n_episodes"} <= set(protocol) else "")
    where = {"reproduced": "all measured", "not reproduced": "none measured"}.get(
        verdict, "inconclusive")
    return _row(claim, verdict,
                f"{where} (novel targets, continuous reward{budget}: TRPO with g_b "
                f"{_n(means['faithful'])}, 140-D TRPO {_n(means['no_behavior'])}, difference "
                f"{_signed(diff[0])} {_ci(*diff[1:])})",
                [src.evidence("reaching", "table1.csv", _table1_rows(src)),
                 src.evidence("reaching", "evaluation.csv")])


def _table1_rows(src: Sources) -> list[int]:
    """The Table I rows of faithful and no_behavior TRPO, novel targets, continuous reward."""
    table = src.read("reaching", "table1.csv")
    if table is None:
        return []
    return list(table[(table.algorithm == "trpo") & (table.targets == "novel")
                      & (table.reward_type == "continuous") & (table.eval_reward == "continuous")
                      & table.variant.isin(["faithful", "no_behavior"])].index)
