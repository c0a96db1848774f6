"""The stages' figures, drawn from their tables (docs/design.md §8; the paper's numbering, §8
*Figure numbers*).

- :func:`fig6_reaching_curves`: the paper's Fig. 6, reaching learning curves (``reaching``);
- :func:`fig7_robot_curves`: the paper's Fig. 7, training on the robot (``robot_tasks``);
- :func:`efficiency_curves`: the data-efficiency runs against attempts (``robot_tasks``);
- :func:`robot_heatmap`, :func:`reaching_heatmap`: the regime map (``regimes``);
- :func:`draws_figure`: Table II on each training draw of the layers (``draws``);
- :func:`behavior_study_figure`: each behaviour model's measures against its faithful-TRPO
  reaching score (``behavior_study``).

Each writes one PNG atomically (matplotlib's Agg backend) and returns its path; the file names
are the ``*_PNG`` constants. The paper's Fig. 8 (feature points) needs the perception model
and its renders, so the perception trial draws it (:mod:`dppt.perception.results`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dppt.experiments import behavior_study, reaching, regimes
from dppt.experiments import draws as draws_study
from dppt.experiments.robot_tasks import PAPER_TABLE2
from dppt.io import atomic_write
from dppt.sim.tasks.reach import REWARD_TYPES
from dppt.stats import t_interval

REACHING_CURVES_PNG = "fig6_reaching_curves.png"  #: the faithful variants, as the paper
REACHING_CURVES_ALL_PNG = "fig6_reaching_curves_all_variants.png"  #: every variant run
ROBOT_CURVES_PNG = "fig7_robot_curves.png"
EFFICIENCY_PNG = "efficiency.png"
ROBOT_HEATMAP_PNG = "robot_heatmap.png"
REACHING_HEATMAP_PNG = "reaching_heatmap.png"
DRAWS_PNG = "draws.png"
BEHAVIOR_STUDY_PNG = "measures_vs_score.png"


def _pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path, dpi: int) -> Path:
    """Write ``fig`` to ``path`` as PNG (atomically), close it, return the path."""
    path = Path(path)
    atomic_write(path, lambda p: fig.savefig(p, dpi=dpi, format="png"))
    _pyplot().close(fig)
    return path


# ----------------------------------------------------------------------------------- reaching
VARIANT_STYLES = {"faithful": "-", "corrected": "--", "sb3_contrib": ":", "no_behavior": "-.",
          "plus": "-"}
ALGORITHM_COLOURS = {"trpo": "tab:blue", "vpg": "tab:green", "reps": "tab:orange", "cem": "tab:red",
           "trpo_replay": "tab:purple", "more": "tab:brown"}


def fig6_reaching_curves(curves: pd.DataFrame, path: str | Path,
                         variants: Sequence[str] = reaching.VARIANTS) -> Path:
    """The paper's Fig. 6: mean reward of the stochastic episodes per iteration (mean ± t 95 %
    band over trials), one panel per reward type, one line per algorithm and variant."""
    plt = _pyplot()
    data = curves[curves.variant.isin(variants)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    for ax, reward_type in zip(axes, REWARD_TYPES, strict=True):
        panel = data[data.reward_type == reward_type]
        lines = reaching.ordered(panel, ["algorithm", "variant"])
        for (algorithm, variant), frame in lines.groupby(["algorithm", "variant"], sort=False):
            pivot = frame.pivot(index="iteration", columns="trial", values="mean_reward")
            mean = pivot.mean(axis=1)
            band = np.array([t_interval(row) for row in pivot.to_numpy()])
            x = pivot.index.to_numpy() + 1
            label = algorithm.upper() + ("" if variant == "faithful" else f" ({variant})")
            colour = ALGORITHM_COLOURS[algorithm]
            ax.plot(x, mean, VARIANT_STYLES[variant], color=colour, label=label)
            ax.fill_between(x, band[:, 0], band[:, 1], color=colour, alpha=0.12)
        n_trials, n_episodes = panel.trial.nunique(), panel.episodes.min()
        ax.set(title=f"{reward_type} reward ({n_trials} trials, mean ± t 95 %)",
               xlabel=f"iteration ({n_episodes} episodes each)", ylabel="average reward")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), frameon=False)
    rows = -(-len(labels) // 4)  # legend rows under the axes, each about 6 % of the height
    fig.tight_layout(rect=(0, 0.06 * rows, 1, 1))
    return _save(fig, path, dpi=120)


# -------------------------------------------------------------------------------- robot tasks
def _search_label(search: str) -> str:
    return "faithful TRPO" if search == "trpo" else search


SEARCH_COLOURS = {"trpo": "tab:blue", "trpo_replay": "tab:purple", "more": "tab:brown"}


def _task_panels(tasks: list[str], sharey: bool = False) -> tuple[Any, Any]:
    """A figure with one panel per task."""
    fig, axes = _pyplot().subplots(1, len(tasks), figsize=(5.2 * len(tasks), 3.6), squeeze=False,
                             sharey=sharey)
    return fig, axes[0]


def _save_panels(fig: Any, axes: Any, path: Path) -> Path:
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path, dpi=100)


def efficiency_curves(curve: pd.DataFrame, path: Path) -> Path:
    """Data efficiency: μ(s)'s reward against attempts on the whole region (mean and min-max
    over seeds), the paper's Table II score as a dashed line, and where each search reaches it."""
    tasks = list(dict.fromkeys(curve.task))
    fig, axes = _task_panels(tasks)
    for ax, task in zip(axes, tasks, strict=True):
        target = PAPER_TABLE2[task][0]
        for search, frame in curve[curve.task == task].groupby("policy_search", sort=False):
            stats = frame.groupby("attempts")["mean_reward"].agg(["mean", "min", "max"])
            colour = SEARCH_COLOURS.get(search)
            ax.plot(stats.index, stats["mean"], "-o", ms=3, color=colour,
                    label=_search_label(search))
            ax.fill_between(stats.index, stats["min"], stats["max"], alpha=0.15, color=colour)
            reached = stats.index[stats["mean"].to_numpy() >= target]
            if len(reached):
                ax.axvline(reached.min(), color=colour, lw=0.8, ls=":")
        ax.axhline(target, color="k", ls="--", lw=1, label=f"paper's Table II ({target})")
        ax.axvline(180, color="grey", lw=0.6)
        ax.set(title=f"{task}: whole region, no distractors", xlabel="attempts on the robot",
               ylabel="reward of μ(s) (fresh scenes)")
    return _save_panels(fig, axes, path)


def fig7_robot_curves(curves: pd.DataFrame, path: Path, attempts_per_iteration: int = 12) -> Path:
    """The paper's Fig. 7: reward of the stochastic policy against attempts (mean ± min-max band
    over seeds), one panel per task, one line per policy search and placement regime (solid: the
    whole region; dashed: the paper's regime)."""
    main = curves[(curves.perception_variant == "paper") & (curves.trained_in == "robot")]
    tasks = list(dict.fromkeys(main.task))
    fig, axes = _task_panels(tasks, sharey=True)
    for ax, task in zip(axes, tasks, strict=True):
        panel = main[main.task == task]
        for (search, regime), frame in panel.groupby(["policy_search", "regime"], sort=False):
            stats = frame.groupby("iteration")["mean_reward"].agg(["mean", "min", "max"])
            attempts = (stats.index + 1) * attempts_per_iteration
            style = "-o" if regime == "whole_region" else "--s"
            colour = SEARCH_COLOURS.get(search)
            where = "whole region" if regime == "whole_region" else "paper regime"
            ax.plot(attempts, stats["mean"], style, ms=3, color=colour,
                    label=f"{_search_label(search)}, {where}")
            ax.fill_between(attempts, stats["min"], stats["max"], alpha=0.12, color=colour)
        ax.set(title=f"Fig. 7, {task}: training on the robot (band: min-max over seeds)",
               xlabel="attempts", ylabel="mean reward (stochastic policy)")
        ax.title.set_fontsize(9)
    return _save_panels(fig, axes, path)


# ------------------------------------------------------------------------------------ regimes
def _heatmap(ax, values: np.ndarray, lows: np.ndarray, highs: np.ndarray, rows: list[str],
             columns: list[str], paper: float, title: str, vmin: float, vmax: float):
    """One annotated heatmap panel (mean and t half-width per cell), outlined in red (and in
    bold) where the cell's interval lies above the paper's value."""
    from matplotlib.patches import Rectangle

    image = ax.imshow(values, cmap="viridis", vmin=vmin, vmax=vmax, aspect="auto")
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            v, low, high = values[i, j], lows[i, j], highs[i, j]
            if np.isnan(v):
                continue
            half = "" if np.isnan(low) else f"\n±{(high - low) / 2:.2f}"
            ax.text(j, i, f"{v:.2f}{half}", ha="center", va="center", fontsize=7,
                    color="black" if v > vmin + 0.6 * (vmax - vmin) else "white",
                    fontweight="bold" if low > paper else "normal")
            if low > paper:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="red",
                                       lw=2))
    ax.set_xticks(range(len(columns)), columns, fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set_title(title, fontsize=9)
    return image


def robot_heatmap(robot: pd.DataFrame, path: Path) -> Path:
    """Mean reward (seed mean ± t half-width) per placement x budget, one panel per task and
    step size; red outline: the interval lies above the paper's Table II value (marked on the
    colour bar)."""
    plt = _pyplot()
    table = regimes.cells(robot)
    tasks, kls = list(dict.fromkeys(table.task)), sorted(set(table.max_kl))
    placements = [p for p in regimes.PLACEMENT_LABELS if p in set(table.placement)]
    budgets = sorted(set(table.attempts))
    fig, axes = plt.subplots(len(tasks), len(kls), figsize=(3.2 * len(kls) + 1.8,
                                                            2.4 * len(tasks) + 0.4),
                             squeeze=False, constrained_layout=True)
    for i, task in enumerate(tasks):
        for j, kl in enumerate(kls):
            frame = table[(table.task == task) & (table.max_kl == kl)]
            grids = [frame.pivot(index="placement", columns="attempts", values=v)
                     .reindex(index=placements, columns=budgets).to_numpy(dtype=float)
                     for v in ("mean_reward", "ci_low", "ci_high")]
            image = _heatmap(axes[i, j], *grids,
                             [regimes.PLACEMENT_LABELS[p] for p in placements],
                             [str(b) for b in budgets], regimes.PAPER_ROBOT[task],
                             f"{regimes.TASK_LABELS[task]}, KL {kl:g}", -1.0, 2.0)
            axes[i, j].set_xlabel("attempts", fontsize=8)
            if j:
                axes[i, j].set_yticklabels([])
        bar = fig.colorbar(image, ax=axes[i].tolist(), fraction=0.04)
        bar.ax.axhline(regimes.PAPER_ROBOT[task], color="red", lw=2)
        bar.set_label(f"mean reward (paper: {regimes.PAPER_ROBOT[task]:.2f})", fontsize=8)
    seeds = int(table.seeds.min())
    fig.suptitle("Regime map: full network, robot world, no distractors (deterministic policy; "
                 f"mean ± t 95 % over {seeds} seeds)", fontsize=9)
    return _save(fig, path, dpi=100)


def reaching_heatmap(table: pd.DataFrame, path: Path) -> Path:
    """Table I's TRPO, novel targets, continuous: trial mean ± t half-width per distinct
    training targets x step size; red outline: the interval lies above the paper's 0.55."""
    plt = _pyplot()
    cell = regimes.reaching_cells(table)
    grid, lows, highs = (cell.pivot(index="n_targets", columns="max_kl", values=v)
                         for v in ("mean_reward", "ci_low", "ci_high"))
    fig, ax = plt.subplots(figsize=(4.2, 3.0))
    image = _heatmap(ax, grid.to_numpy(dtype=float), lows.to_numpy(dtype=float),
                     highs.to_numpy(dtype=float), [str(k) for k in grid.index],
                     [f"KL {kl:g}" for kl in grid.columns], regimes.PAPER_REACHING,
                     "Reaching (Table I TRPO), novel targets, continuous", -0.5, 1.0)
    ax.set_ylabel("distinct training targets", fontsize=8)
    bar = fig.colorbar(image, ax=ax)
    bar.ax.axhline(regimes.PAPER_REACHING, color="red", lw=2)
    bar.set_label(f"mean reward (paper: {regimes.PAPER_REACHING:.2f})", fontsize=8)
    fig.tight_layout()
    return _save(fig, path, dpi=100)


# -------------------------------------------------------------------------------- model draws
def draws_figure(runs: pd.DataFrame, table: pd.DataFrame, path: Path,
                 distractors: str = "none") -> Path:
    """Per task and regime: each draw's mean and t interval over seeds (one colour per draw)
    for each policy search, beside the interval over draws and seeds (black); the paper's
    Table II value dashed."""
    plt = _pyplot()
    draws = draws_study.per_draw(runs)
    draws, table = (f[f.distractors == distractors] for f in (draws, table))
    tasks, regimes = list(dict.fromkeys(table.task)), list(dict.fromkeys(table.regime))
    searches = list(dict.fromkeys(table.policy_search))
    n_draws = int(draws.draw.max()) + 1
    fig, axes = plt.subplots(len(tasks), len(regimes), figsize=(3.4 * len(regimes) + 0.6,
                                                                2.6 * len(tasks) + 0.5),
                             squeeze=False, constrained_layout=True)
    colours = plt.cm.viridis(np.linspace(0.1, 0.8, n_draws))
    for i, task in enumerate(tasks):
        for j, regime in enumerate(regimes):
            ax = axes[i, j]
            for k, search in enumerate(searches):
                mine = draws[(draws.task == task) & (draws.regime == regime)
                             & (draws.policy_search == search)].sort_values("draw")
                for _, d in mine.iterrows():
                    x = k + 0.12 * (d.draw - (n_draws - 1) / 2) - 0.12
                    ax.errorbar(x, d.mean_reward, yerr=[[d.mean_reward - d.ci_low],
                                                        [d.ci_high - d.mean_reward]],
                                fmt="o", ms=4, color=colours[int(d.draw)], capsize=2,
                                label=f"draw {int(d.draw)}" if k == 0 else None)
                c = table[(table.task == task) & (table.regime == regime)
                          & (table.policy_search == search)]
                if len(c):
                    c = c.iloc[0]
                    x = k + 0.12 * (n_draws + 1) / 2
                    ax.errorbar(x, c.mean_reward, yerr=[[c.mean_reward - c.ci_low],
                                                        [c.ci_high - c.mean_reward]],
                                fmt="s", ms=5, color="black", capsize=3,
                                label="over draws and seeds" if k == 0 else None)
            paper = PAPER_TABLE2[task][0] if distractors == "none" else np.nan
            if np.isfinite(paper):
                ax.axhline(paper, color="red", ls="--", lw=1, label="paper (TRPO)")
            ax.set_xticks(range(len(searches)), searches, fontsize=8)
            labels = (draws_study.TASK_LABELS.get(task, task),
                      draws_study.REGIME_LABELS.get(regime, regime))
            ax.set_title(", ".join(labels), fontsize=9)
            ax.set_ylabel("mean reward", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6, loc="lower right")
    condition = "without distractors" if distractors == "none" else f"{distractors} distractors"
    fig.suptitle(f"Table II ({condition}) on {n_draws} training draws of f_p and g_b: t 95 % "
                 "intervals over seeds, and over draws and seeds", fontsize=9)
    return _save(fig, path, dpi=120)


__all__ = ["DRAWS_PNG", "EFFICIENCY_PNG", "REACHING_CURVES_ALL_PNG", "REACHING_CURVES_PNG",
           "REACHING_HEATMAP_PNG", "ROBOT_CURVES_PNG", "ROBOT_HEATMAP_PNG", "draws_figure",
           "efficiency_curves", "fig6_reaching_curves", "fig7_robot_curves", "reaching_heatmap",
           "robot_heatmap"]


# --------------------------------------------------------------------------- behaviour study
def behavior_study_figure(models: pd.DataFrame, correlation: pd.DataFrame, path: Path,
                          search: str = "trpo") -> Path:
    """One panel per measure: each model's measure against its novel-target score (continuous
    reward, mean and t 95 % interval over trials) under ``search``, the paper's 0.55 dashed,
    Spearman's rho in the title. VAEs are circles coloured by latent size (today's model
    ringed, its further draws triangles), the PCA baseline squares."""
    plt = _pyplot()
    column = behavior_study.score_column(search, "continuous")
    measures = [m for m in behavior_study.MEASURES if m in models]
    cols = 4
    rows = -(-len(measures) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.7 * rows), sharey=True,
                             squeeze=False)
    dims = sorted(models["latent_dim"].unique())
    colours = {d: plt.cm.viridis(i / max(1, len(dims) - 1)) for i, d in enumerate(dims)}
    rho = correlation[correlation["search"] == search].set_index("measure")
    for ax, measure in zip(axes.flat, measures, strict=False):
        for _, r in models.iterrows():
            marker = "s" if r["kind"] == "pca" else ("^" if r["draw"] else "o")
            y, low, high = r[column], r[column + "_low"], r[column + "_high"]
            ax.errorbar(r[measure], y, yerr=[[y - low], [high - y]], fmt=marker,
                        color=colours[r["latent_dim"]], ms=5, capsize=2, lw=0.8,
                        mec="black" if r["model"] == behavior_study.REFERENCE else "none")
        ax.axhline(behavior_study.PAPER_TRPO_NOVEL, color="0.4", ls="--", lw=0.8)
        title = measure.replace("_", " ")
        if measure in rho.index and np.isfinite(rho.loc[measure, "spearman"]):
            title += f"\nrho {rho.loc[measure, 'spearman']:+.2f}"
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(measures):]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{_search_label(search)}, novel", fontsize=8)
    handles = [plt.Line2D([], [], marker="o", ls="", color=colours[d], label=f"VAE, latent {d}")
               for d in dims if (models[(models["kind"] == "vae")]["latent_dim"] == d).any()]
    handles += [plt.Line2D([], [], marker="s", ls="", color="0.5", label="PCA"),
                plt.Line2D([], [], marker="^", ls="", color="0.5", label="today's VAE, redrawn"),
                plt.Line2D([], [], color="0.4", ls="--", label="paper (0.55)")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return _save(fig, path, 110)
