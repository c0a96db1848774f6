"""The behaviour-model study: what makes a behaviour layer good for policy search, and does any
model or reaching factor bring faithful TRPO to the paper's 0.55 (beyond the paper;
docs/behavior-study.md).

- :func:`family`: the grasp behaviour models of a :class:`~dppt.protocols.BehaviorStudyProtocol`
  by name: the VAE over latent size x KL weight (``vae_z5_b0.05`` is today's model), more
  training draws of today's VAE (``..._draw1``), and the PCA baseline (``pca_z5``).
- :func:`measure_configs`: one measure trial per model (:func:`dppt.behavior.measures.measure`).
- :func:`reach_configs`: Table I's reaching trials (:func:`dppt.experiments.reaching.run_trial`)
  in each model's latent space, for every policy search x reward x trial; :func:`factor_configs`:
  faithful TRPO on today's VAE over the target region's area x the policy's initial std. The
  trials of today's VAE at the reference factors are Table I's own.
- Tables: :func:`models_table` (one row per model: measures and novel-target scores with t 95 %
  intervals over trials), :func:`scores_table`, :func:`factors_table`, :func:`factors_summary`,
  :func:`correlations` (each measure against each search's score across the family) and
  :func:`reading`, generated from them. The figure: :mod:`dppt.experiments.figures`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pandas as pd

from dppt.behavior.measures import MeasureConfig
from dppt.behavior.model import BehaviorModel, behavior_model
from dppt.experiments import reaching
from dppt.protocols import PAPER_ALGORITHMS, BehaviorStudyProtocol, make_protocol
from dppt.stats import rank_correlation, slope_interval, t_interval

#: paper Table I: faithful TRPO, novel targets, continuous reward
PAPER_TRPO_NOVEL = 0.55
#: the measures of a model (:func:`dppt.behavior.measures.measure_model`), in table order
MEASURES = ("recon_tool_error_cm_median", "prior_valid_fraction", "coverage_cm_median",
            "precision_trajectory", "recall_trajectory", "precision_outcome", "recall_outcome",
            "active_units", "disentanglement", "local_linearity_trajectory",
            "local_linearity_outcome", "outcome_scale_cm", "prior_spread_cm", "zero_offset_cm")
REFERENCE = "vae_z5_b0.05"  #: today's behaviour model (the behaviour protocol's defaults)


def variant_of(algorithm: str) -> str:
    """Table I's variant of a policy search: ``faithful`` for the paper's, else ``plus``."""
    return "faithful" if algorithm in PAPER_ALGORITHMS else "plus"


def family(protocol: BehaviorStudyProtocol) -> dict[str, BehaviorModel]:
    """The study's behaviour models by name, in table order: the VAE grid, the further draws of
    today's VAE, the PCA baselines."""
    p = protocol

    def behaviour(**knobs: Any) -> Any:
        return make_protocol("behavior", p.profile, behaviors=("grasp",), **knobs)

    models = {f"vae_z{z}_b{b:g}": behavior_model("grasp", behaviour(latent_dim=z, kl_weight=b))
              for z in p.latent_dims for b in p.kl_weights}
    reference = behaviour()
    models |= {f"vae_z{reference.latent_dim}_b{reference.kl_weight:g}_draw{d}":
               behavior_model("grasp", behaviour(draw=d)) for d in range(1, p.draws)}
    models |= {f"pca_z{z}": behavior_model("grasp", behaviour(latent_dim=z), kind="pca")
               for z in p.linear_latent_dims}
    return models


def describe(name: str, spec: BehaviorModel) -> dict[str, Any]:
    """The columns that say what a model is: name, kind, latent size, KL weight, draw."""
    draw = int(name.rsplit("_draw", 1)[1]) if "_draw" in name else 0
    return {"model": name, "kind": spec.kind, "latent_dim": spec.vae.latent_dim,
            "kl_weight": spec.vae.kl_weight if spec.kind == "vae" else float("nan"),
            "draw": draw}


# --------------------------------------------------------------------------------------- trials
def measure_configs(protocol: BehaviorStudyProtocol) -> list[MeasureConfig]:
    """One :class:`~dppt.behavior.measures.MeasureConfig` per model of :func:`family`."""
    p = protocol
    return [MeasureConfig(name, spec, p.n_measure, p.k_nearest, p.n_anchors, p.n_neighbours,
                          p.neighbourhood) for name, spec in family(p).items()]


def _reaching_plan(protocol: BehaviorStudyProtocol, algorithms: tuple[str, ...],
                   reward_types: tuple[str, ...], **knobs: Any) -> list[reaching.TrialConfig]:
    variants = tuple(dict.fromkeys(variant_of(a) for a in algorithms))
    return reaching.plan(make_protocol("reaching", protocol.profile, algorithms=algorithms,
                                       variants=variants, reward_types=reward_types,
                                       trials=protocol.trials, **knobs))


def reach_configs(protocol: BehaviorStudyProtocol) -> list[tuple[str, reaching.TrialConfig]]:
    """(model name, Table I trial in its latent space) for every model x search x reward x
    trial; today's VAE's are Table I's own trials."""
    base = _reaching_plan(protocol, protocol.policy_searches, protocol.reward_types)
    return [(name, replace(c, behavior=spec)) for name, spec in family(protocol).items()
            for c in base]


def factor_configs(protocol: BehaviorStudyProtocol) -> list[reaching.TrialConfig]:
    """Faithful TRPO on today's VAE, continuous reward, over region area x initial std."""
    return [replace(c, region_area=area)
            for area in protocol.region_areas for std in protocol.init_stds
            for c in _reaching_plan(protocol, ("trpo",), ("continuous",), init_std=std)]


# --------------------------------------------------------------------------------------- tables
def evaluation_frame(named: list[tuple[str, reaching.TrialResult]]) -> pd.DataFrame:
    """Every trial's evaluation rows with the model's name in front (long, tidy)."""
    frames = [r.evaluation.assign(model=name) for name, r in named]
    table = pd.concat(frames, ignore_index=True)
    return table[["model", *[c for c in table.columns if c != "model"]]]


def scores_table(evaluation: pd.DataFrame) -> pd.DataFrame:
    """Table I per model: mean over trials with a t 95 % interval, each policy under the reward
    it was trained with."""
    keys = ["model", "algorithm", "reward_type", "targets"]
    own = evaluation[evaluation["eval_reward"] == evaluation["reward_type"]]
    rows = []
    for group, frame in own.groupby(keys, sort=False):
        values = frame.sort_values("trial")["mean_reward"].to_numpy()
        low, high = t_interval(values)
        rows.append({**dict(zip(keys, group, strict=True)), "mean_reward": values.mean(),
                     "ci_low": low, "ci_high": high, "n_trials": len(values),
                     "mean_distance_cm": frame["mean_distance_cm"].mean()})
    return pd.DataFrame.from_records(rows)


def score_column(algorithm: str, reward_type: str) -> str:
    """The models table's column of a search's novel-target score under a reward."""
    return f"{algorithm}_{reward_type}"


def models_table(models: dict[str, BehaviorModel], records: list[dict[str, Any]],
                 scores: pd.DataFrame) -> pd.DataFrame:
    """One row per model of ``models`` (:func:`family`): what it is (:func:`describe`), its
    measures (``records``, by model name), and per search and reward its novel-target score
    with the t 95 % interval over trials (``<search>_<reward>[_low|_high]``)."""
    measured = {r["model"]: r for r in records}
    table = pd.DataFrame.from_records([{**describe(name, spec), **measured.get(name, {})}
                                       for name, spec in models.items()])
    novel = scores[scores["targets"] == "novel"]
    for (algorithm, reward), frame in novel.groupby(["algorithm", "reward_type"], sort=False):
        column = score_column(algorithm, reward)
        by_model = frame.set_index("model")
        for suffix, source in (("", "mean_reward"), ("_low", "ci_low"), ("_high", "ci_high")):
            table[column + suffix] = table["model"].map(by_model[source])
    return table


def factors_table(results: list[reaching.TrialResult]) -> pd.DataFrame:
    """One row per factor trial: region area, initial std, trial, and its continuous-reward
    score and distance on the novel and the training targets."""
    rows = []
    for result in results:
        c, ev = result.config, result.evaluation
        ev = ev[ev["eval_reward"] == "continuous"].set_index("targets")
        rows.append({"region_area": c.region_area, "init_std": c.init_std, "trial": c.trial,
                     "novel_reward": ev.loc["novel", "mean_reward"],
                     "training_reward": ev.loc["training", "mean_reward"],
                     "novel_distance_cm": ev.loc["novel", "mean_distance_cm"],
                     "training_distance_cm": ev.loc["training", "mean_distance_cm"]})
    return pd.DataFrame.from_records(rows).sort_values(
        ["region_area", "init_std", "trial"], ascending=[False, True, True], kind="stable"
    ).reset_index(drop=True)


def factors_summary(factors: pd.DataFrame) -> pd.DataFrame:
    """Per (region area, initial std): the novel-target mean with its t 95 % interval."""
    rows = []
    for (area, std), frame in factors.groupby(["region_area", "init_std"], sort=False):
        low, high = t_interval(frame["novel_reward"])
        rows.append({"region_area": area, "init_std": std, "novel_reward":
                     frame["novel_reward"].mean(), "ci_low": low, "ci_high": high,
                     "n_trials": len(frame), "paper": PAPER_TRPO_NOVEL})
    return pd.DataFrame.from_records(rows)


def correlations(models: pd.DataFrame, searches: tuple[str, ...],
                 reward_type: str = "continuous") -> pd.DataFrame:
    """Each measure against each search's novel-target score across the family: Spearman's rho
    with its 95 % interval and, with m measures tested, whether its Bonferroni interval (level
    1 - 0.05 / m) excludes 0; and the least-squares slope with its t 95 % interval and R²."""
    rows = []
    level = 1 - 0.05 / len(MEASURES)
    for algorithm in searches:
        score = models.get(score_column(algorithm, reward_type))
        if score is None:
            continue
        for m in MEASURES:
            rho, low, high = rank_correlation(models[m], score)
            _, adj_low, adj_high = rank_correlation(models[m], score, level)
            slope, s_low, s_high, r2 = slope_interval(models[m], score)
            rows.append({"search": algorithm, "measure": m, "n_models": int(
                (models[m].notna() & score.notna()).sum()), "spearman": rho,
                "ci_low": low, "ci_high": high,
                "excludes_zero_adjusted": bool(adj_low > 0 or adj_high < 0),
                "slope": slope, "slope_low": s_low, "slope_high": s_high, "r2": r2})
    return pd.DataFrame.from_records(rows)


#: the measures the family's Markdown table shows (every one is in ``models.csv``)
TABLE_MEASURES = ("recon_tool_error_cm_median", "prior_valid_fraction", "recall_trajectory",
                  "precision_outcome", "recall_outcome", "active_units", "disentanglement",
                  "local_linearity_outcome", "outcome_scale_cm", "zero_offset_cm")


def family_table(models: pd.DataFrame, reward_type: str = "continuous") -> pd.DataFrame:
    """The family as strings, one row per model (index): kind, latent size, KL weight, the
    :data:`TABLE_MEASURES` and each search's novel-target score ``mean [low, high]``."""
    table = pd.DataFrame(index=pd.Index(models["model"], name="model"))
    table["kind"] = models["kind"].to_numpy()
    table["latent"] = models["latent_dim"].astype(int).astype(str).to_numpy()
    table["KL weight"] = [f"{b:g}" if b == b else "" for b in models["kl_weight"]]
    for m in TABLE_MEASURES:
        if m in models:
            table[m.replace("_", " ")] = [f"{v:.3g}" for v in models[m]]
    for column in [c for c in models.columns if c.endswith(f"_{reward_type}")]:
        search = column[: -len(reward_type) - 1]
        table[f"{search} (novel)"] = [
            _cell(r[column], r[column + "_low"], r[column + "_high"])
            for _, r in models.iterrows()]
    return table


# -------------------------------------------------------------------------------------- reading
def _cell(mean: float, low: float, high: float) -> str:
    return f"{mean:.2f} [{low:.2f}, {high:.2f}]"


def reading(models: pd.DataFrame, correlation: pd.DataFrame, summary: pd.DataFrame) -> str:
    """What the study measured, generated from its tables: the family's faithful-TRPO range,
    which measure predicts it (rank correlation, Bonferroni over the measures), and which
    models and reaching factors have an interval that includes the paper's 0.55 or more."""
    column = score_column("trpo", "continuous")
    lines = ["# Reading: which behaviour model makes policy search data-efficient?", ""]
    if column not in models or models[column].isna().all():
        return "\n".join([*lines, "No faithful-TRPO scores were measured.", ""])
    m = models.dropna(subset=[column])
    best, worst = m.loc[m[column].idxmax()], m.loc[m[column].idxmin()]
    lines.append(f"Faithful TRPO on novel targets (continuous reward, {int(len(m))} models, "
                 f"mean over trials with t 95 % intervals): from "
                 f"{_cell(worst[column], worst[column + '_low'], worst[column + '_high'])} "
                 f"(`{worst['model']}`) to "
                 f"{_cell(best[column], best[column + '_low'], best[column + '_high'])} "
                 f"(`{best['model']}`); the paper reports {PAPER_TRPO_NOVEL}.")
    draws = m[m["model"].str.startswith(REFERENCE)]
    if len(draws) > 1:
        lines.append(f"Today's VAE over its {len(draws)} training draws: "
                     f"{draws[column].min():.2f} to {draws[column].max():.2f}: what a "
                     f"retrained model alone moves.")
    reach = m[m[column + "_high"] >= PAPER_TRPO_NOVEL]["model"].tolist()
    lines.append("")
    lines.append(
        f"Models whose interval includes {PAPER_TRPO_NOVEL} or lies above it: "
        + (", ".join(f"`{r}`" for r in reach) if reach else "none") + ".")
    if REFERENCE in set(m["model"]):
        ref = m[m["model"] == REFERENCE].iloc[0]
        better = m[m[column + "_low"] > ref[column + "_high"]]["model"].tolist()
        lines.append(f"Models whose interval lies above today's VAE's "
                     f"({_cell(ref[column], ref[column + '_low'], ref[column + '_high'])}): "
                     + (", ".join(f"`{r}`" for r in better) if better else "none") + ".")
    c = correlation[correlation["search"] == "trpo"].dropna(subset=["spearman"])
    if len(c):
        top = c.loc[c["spearman"].abs().idxmax()]
        held = c[c["excludes_zero_adjusted"]]["measure"].tolist()
        lines += ["", f"Strongest rank correlation with faithful TRPO: `{top['measure']}`, "
                  f"rho = {_cell(top['spearman'], top['ci_low'], top['ci_high'])} over "
                  f"{int(top['n_models'])} models. With {len(MEASURES)} measures tested, "
                  "the ones whose Bonferroni interval excludes 0: "
                  + (", ".join(f"`{h}`" for h in held) if held else "none") + "."]
        plus = correlation[(correlation["search"] != "trpo")
                           & correlation["excludes_zero_adjusted"]]
        if len(plus):
            lines.append("For the plus search: " + ", ".join(
                f"`{r.measure}` (rho {r.spearman:.2f})" for r in plus.itertuples()) + ".")
    if len(summary):
        top = summary.loc[summary["novel_reward"].idxmax()]
        reached = summary[summary["ci_high"] >= PAPER_TRPO_NOVEL]
        lines += ["", "Reaching factors on today's VAE (faithful TRPO, novel targets): best "
                  f"at area {top['region_area']:g} and initial std {top['init_std']:g}, "
                  f"{_cell(top['novel_reward'], top['ci_low'], top['ci_high'])}; cells whose "
                  f"interval includes {PAPER_TRPO_NOVEL} or lies above it: "
                  + (", ".join(f"area {r.region_area:g} x std {r.init_std:g}"
                               for r in reached.itertuples()) if len(reached) else "none")
                  + "."]
    lines += ["", "The claims table's Table I row applies its rule (an interval above the paper's "
              "value less 0.05) to every model and factor cell.", ""]
    return "\n".join(lines)


__all__ = ["MEASURES", "PAPER_TRPO_NOVEL", "REFERENCE", "correlations",
           "describe", "evaluation_frame", "factor_configs", "factors_summary",
           "factors_table", "family", "family_table", "measure_configs",
           "models_table", "reach_configs", "reading", "score_column", "scores_table",
           "variant_of"]
