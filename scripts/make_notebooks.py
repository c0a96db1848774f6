"""Write the four report notebooks in ``notebooks/`` (stored in git without outputs).

    .venv/bin/python scripts/make_notebooks.py          # rewrite them
    .venv/bin/python scripts/make_notebooks.py --check  # exit 1 if they differ from this script

Each notebook: a title and the paper's protocol, a ``parameters`` cell (papermill; type
annotations are checked by ``dppt.reproduce.report.check_parameters``), a cell that validates the
parameters and runs the stage through the library (finished trials come from the cache, so a
re-run is fast), then the tables beside the paper's values and the figures. Output cells carry
tags (``table1``, ``fig5``, ...) that the tests look for in executed notebooks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
COMMON_PARAMETERS = '''\
from typing import Optional  # papermill's inspection reads Optional[...], not "X | None"

profile: str = "paper"  # tiny (tests), quick (minutes) or paper
results_dir: Optional[str] = None  # where the stage writes its tables (None: results/{stage})
jobs: int = 1  # trials run in parallel
backend: str = "loky"  # loky (local processes) or ray
'''
SETUP = '''\
import os

os.environ.setdefault("MUJOCO_GL", "egl")
from pathlib import Path

import pandas as pd
from IPython.display import HTML, Image, Markdown, display

from dppt.io import REPO_ROOT
from dppt.reproduce import run_stage, tables
from dppt.reproduce.report import notebook_parameters

params = notebook_parameters("{notebook}", globals())  # names and types, before any work
out = Path(results_dir) if results_dir else REPO_ROOT / "results" / "{stage}"
options = {{k: v for k, v in params.items() if k not in ("profile", "results_dir", "jobs",
                                                        "backend")}}
stage = run_stage("{stage}", profile, out, jobs=jobs, backend=backend, progress=False,
                  **options)
where = out.resolve().relative_to(REPO_ROOT) if out.resolve().is_relative_to(REPO_ROOT) else out
display(Markdown(f"Profile **{{profile}}**: {{len(stage.sweep.trials)}} trials "
                 f"({{stage.sweep.cached}} loaded from the cache, {{stage.sweep.ran}} run now; "
                 f"{{stage.provenance['sweep']['compute_seconds']:.0f}} s of compute in all); "
                 f"tables and figures in `{{where}}`."))
'''
PROVENANCE = '''\
prov = stage.provenance
display(pd.Series({"commit": prov["git_commit"], "profile": prov["profile"],
                   "finished": prov["finished"], "trials": prov["sweep"]["trials"],
                   "compute seconds": prov["sweep"]["compute_seconds"],
                   "wall seconds (last write)": prov["sweep"]["wall_seconds"],
                   "machine": f"{prov['machine']['platform']}, {prov['machine']['cpus']} CPUs"},
                  name="provenance").to_frame())
'''


def code(source: str, *tags: str) -> nbformat.NotebookNode:
    cell = new_code_cell(source.strip("\n"))
    if tags:
        cell.metadata["tags"] = list(tags)
    return cell


def markdown(source: str) -> nbformat.NotebookNode:
    return new_markdown_cell(source.strip("\n"))


def notebook(name: str, stage: str, intro: str, parameters: str, body: list,
             outro: str) -> nbformat.NotebookNode:
    nb = new_notebook(cells=[
        markdown(intro),
        code(COMMON_PARAMETERS.replace("{stage}", stage) + parameters, "parameters"),
        code(SETUP.format(notebook=name, stage=stage)),
        *body,
        markdown(outro),
        code(PROVENANCE, "provenance"),
    ])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3 (ipykernel)",
                                 "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    for i, cell in enumerate(nb.cells):  # stable ids: regenerating gives identical files
        cell["id"] = f"{name}-{i}"
    return nb


def behavior_models() -> nbformat.NotebookNode:
    intro = """
# Behaviour super-layer: trajectory VAEs

**What the paper did** (Sec. III-B, IV-A). Two variational autoencoders, one for grasping and one
for ball throwing, each trained on 10 000 motor trajectories gathered in the Gazebo simulator.
A trajectory is 20 steps × 7 joint velocities (2 s at 10 Hz, 140 values); the encoder has
1000-500 units and separate 250-unit branches for the mean and the variance of a 5-D latent
code. The decoder, u<sub>t:t+T</sub> = g<sub>b</sub>(a<sub>t</sub>), is then frozen and used
unchanged on the robot: the policy only picks a point a<sub>t</sub> on this 5-D action manifold.

**What we do differently, and why.** The `sim` MuJoCo world plays Gazebo. The paper does not say
how its training trajectories were made, so *blind controllers* (vision-free motion generators)
make them: minimum-jerk joint motions towards inverse-kinematics solutions of random table
points with random via points (grasp, also used by reaching), and swings with random amplitudes
and timing (throw), executed in batch with `mujoco.rollout`. The paper reports no numbers for
the VAEs; we measure what matters for policy search on the action manifold: how well a
trajectory is reconstructed (at the tool frame, in cm), whether decoded *prior* samples are valid
(within the joint limits before clipping), and whether they cover the region the training
trajectories reach.

Run it with other parameters, e.g. `papermill notebooks/behavior_models.ipynb out.ipynb
-p profile quick -y "behaviors: [grasp]"`.
"""
    params = 'behaviors: Optional[list[str]] = None  # grasp and/or throw (None: both)\n'
    body = [
        markdown("## Quality of the behaviour models"),
        code("display(HTML(tables.behavior_summary(stage.tables['summary']).to_html()))",
             "behavior_summary"),
        markdown("""
## Reconstructions and latent traversals

Reconstructions: training trajectories (joint velocities over the 20 steps) beside their
decoded reconstructions. Traversals: decoded trajectories along each latent dimension, and where
decoded prior samples end up compared with the training outcomes.
"""),
        code("""\
for path in sorted(out.glob("*_reconstructions.png")) + sorted(out.glob("*_traversal.png")):
    display(Markdown(f"**{path.stem.replace('_', ' ')}**"), Image(filename=path))""",
             "figures"),
    ]
    outro = """
**What to look at.** Prior samples should be valid (a fraction close to 1: the policy's
initial N(0, I) exploration then produces executable motions) and cover the training outcomes
(coverage distances of a few cm); all 5 latent units should be active. A larger KL weight
smooths the manifold at the cost of reconstruction error (the weight is in the model config).
"""
    return notebook("behavior_models", "behavior", intro, params, body, outro)


def perception() -> nbformat.NotebookNode:
    intro = """
# Perception super-layer: spatial autoencoder (Fig. 7)

**What the paper did** (Sec. III-A, IV-C). A spatial autoencoder after Finn et al. (2016): four
convolutional layers and a spatial soft arg-max turn a 200×200 image into 8 feature points
(16 numbers), s<sub>t</sub> = f<sub>p</sub>(o<sub>t</sub>), trained to reconstruct the task object
only. The data: 50 images of a Pikachu toy at different places on the table, expanded to 5400
by displacing the toy by a few pixels and overlaying distractors. Fig. 7 shows the feature
points with known and unknown distractors; with unknown ones, some points wrongly cluster on the
distractors.

**What we do differently, and why.** The `robot` world's overhead camera renders the images and
segmentation masks give exact composites. The paper only shows Fig. 7; we also *measure* how well
the 16 features locate the object: a linear read-out to the table position (cm), on real renders
with no, known and unknown distractors placed physically in the scene, not composites. Beyond the
paper, the `robust` variant adds a procedural family of distractors to the training set.
"""
    params = ('variants: Optional[list[str]] = None  # paper and/or robust (None: both)\n'
              'seed: int = 0  # dataset, training and evaluation seed\n')
    body = [
        markdown("## Object localisation from the feature points"),
        code("display(HTML(tables.perception_summary(stage.tables['summary']).to_html()))",
             "perception_summary"),
        markdown("## Fig. 7: feature points with known (top) and unknown (bottom) distractors"),
        code("""\
for path in sorted(out.glob("*_features.png")):
    display(Markdown(f"**{path.stem.split('_')[0]} dataset**"), Image(filename=path))""",
             "fig7"),
        markdown("## Training samples: composites and their clean targets"),
        code("""\
for path in sorted(out.glob("*_dataset.png")):
    display(Image(filename=path))""", "dataset"),
    ]
    outro = """
**What to look at.** As in the paper, the error with *known* distractors should stay close to the
error without distractors, and *unknown* distractors should hurt (feature points drift towards
them in Fig. 7). The `robust` variant shows how much of that gap more varied training data
closes.
"""
    return notebook("perception", "perception", intro, params, body, outro)


def reaching() -> nbformat.NotebookNode:
    intro = """
# Simulated reaching: Fig. 5 and Table I

**What the paper did** (Sec. IV-B). A policy super-layer (a small Gaussian MLP from the 2-D target
to the 5-D action) in front of the frozen grasp behaviour decoder learns to move the end effector
to points on a table, from one terminal reward per episode: continuous r = 1 − ‖p − p*‖<sup>½</sup>
or its discretisation to {+1, +0.5, −0.5, −1}. TRPO, REPS, CEM and VPG (rllab, default
parameters), 3 independent trials × 15 iterations × 25 episodes; Fig. 5 shows the average reward
per iteration, Table I the deterministic policy (mean action) on the training and on novel
targets.

**What we do differently, and why.** The `sim` MuJoCo world replaces Gazebo; distances are in
decimetres (the only unit in which Table I's values are possible). Algorithms are hand-written
with rllab's defaults (`faithful`), including two known flaws of those defaults in this one-step
setting: REPS' dual lacks the initial-state term (its weights become reward-independent) and CEM
with 25 samples keeps a single elite (its std collapses). Beyond the paper: `corrected` variants
of both, a peer implementation (sb3-contrib's TRPO), the ablation without the behaviour layer
(TRPO directly over the 140-D trajectory), and 10 trials with bootstrap intervals at the `paper`
profile (its first 3 trials are exactly the 3-trial protocol).
"""
    params = '''\
trials: Optional[int] = None  # independent trials (None: the profile's)
algorithms: Optional[list[str]] = None  # trpo, vpg, reps, cem (None: all)
variants: Optional[list[str]] = None  # faithful, corrected, sb3_contrib, no_behavior (None: all)
reward_types: Optional[list[str]] = None  # continuous, discrete (None: both)
seed: int = 0
'''
    body = [
        markdown("## Table I: deterministic policies, beside the paper's values"),
        code("""\
table = tables.table1_beside_paper(stage.tables["table1"], stage.tables["references"])
display(HTML(table.to_html()))""", "table1"),
        markdown("""
The *reference* rows are not policies: the untrained policy (its mean action is 0 for every
target, so it always decodes the same trajectory: where a search that never moves its mean
stays) and the best of many prior samples through g<sub>b</sub> (what the behaviour layer can
reach at all).
"""),
        markdown("## Fig. 5: average reward of the stochastic policy per iteration"),
        code('display(Image(filename=out / "fig5.png"))', "fig5"),
        code("""\
if (out / "fig5_extended.png").exists():
    display(Markdown("Every variant:"), Image(filename=out / "fig5_extended.png"))""",
             "fig5_extended"),
        markdown("## Final distance to the target (cm), deterministic policy"),
        code("""\
t1 = stage.tables["table1"]
t1 = t1[t1.eval_reward == t1.reward_type]
display(t1.pivot_table(index=["algorithm", "variant"], columns=["targets", "reward_type"],
                       values="mean_distance_cm", sort=False).round(1))""", "distance"),
    ]
    outro = """
**What to look at.** TRPO should learn fastest and its deterministic policy should generalise to
novel targets (training and novel columns close). REPS and VPG staying near zero and CEM being
unstable is what the paper reports; the `corrected` rows show how much of that comes from the
defaults' flaws rather than from the algorithms.
"""
    return notebook("reaching", "reaching", intro, params, body, outro)


def robot_tasks() -> nbformat.NotebookNode:
    intro = """
# Grasping and ball throwing on the robot: Fig. 6 and Table II

**What the paper did** (Sec. IV-C). The full network, image → feature points → action → 2 s
trajectory, with the perception and behaviour super-layers frozen, learns grasping and ball
throwing on a real PR2 with TRPO: 15 iterations × 12 attempts (180 attempts, about one hour on the
robot). Rewards: grasping +2 on success, otherwise the continuous reach reward (touching ≈ +1);
throwing +2 hit, +1 close, −1 far. Fig. 6 shows the training progress, Table II the deterministic
policy over 12 attempts with no, known and unknown distractors (one run per task).

**What we do differently, and why.** The `robot` MuJoCo world stands in for the real PR2: the same
kinematics with perturbed dynamics, actuation, camera and per-episode execution noise, so the
behaviour models (trained in `sim`) meet a real gap. Beyond the paper: several seeds with
bootstrap intervals, the `robust` perception variant, and the policy trained in `sim` and
evaluated unchanged on the robot (`trained_in = sim`), which shows what training the policy layer
on the robot absorbs.
"""
    params = '''\
seeds: Optional[int] = None  # runs per configuration (None: the profile's)
tasks: Optional[list[str]] = None  # grasp, throw (None: both)
perception_variants: Optional[list[str]] = None  # paper, robust (None: both)
trained_in: Optional[list[str]] = None  # robot, sim (None: both)
'''
    body = [
        markdown("## Table II: deterministic policies, beside the paper's values"),
        code("display(HTML(tables.table2_beside_paper(stage.tables['table2']).to_html()))",
             "table2"),
        markdown("## Fig. 6: training progress on the robot"),
        code('display(Image(filename=out / "fig6.png"))', "fig6"),
        markdown("## Success rates of the deterministic policies"),
        code("""\
t2 = stage.tables["table2"]
display(t2.pivot_table(index=["task", "perception_variant", "trained_in"],
                       columns="distractors", values="success_rate", sort=False).round(2))""",
             "success"),
        markdown("""
## Which layer limits Table II?

Measured without the perception layer (`dppt.experiments.robot_diagnostics`): the *behaviour
ceiling* (the best of many decoded prior samples per scene: what a perfect policy over the frozen
decoder could get) and *oracle-state TRPO* (the paper's protocol with the true object position as
the state, at the paper's budget and at four times it). Perception's own error is in the
perception report.
"""),
        code("""\
from dppt.experiments.robot_diagnostics import summary

display(HTML(summary(stage.tables["diagnosis"]).round(2).to_html(index=False)))""",
             "diagnosis"),
    ]
    outro = """
**What to look at.** The paper's policies average above 1 without distractors (1.58 throwing,
1.13 grasping), stay close with known distractors and drop with unknown ones. Where ours fall
short, the diagnosis says which layer limits them: a behaviour ceiling well above 1 with an
oracle-state TRPO that stays low at the paper's budget and climbs with four times it points at
the policy-search budget, not at the decoder or the features. The `sim`-trained rows show the gap
between the worlds that training on the robot closes.
"""
    return notebook("robot_tasks", "robot_tasks", intro, params, body, outro)


BUILDERS = (behavior_models, perception, reaching, robot_tasks)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="only check that the notebooks are up to date")
    args = parser.parse_args(argv)
    stale = []
    for build in BUILDERS:
        path = NOTEBOOKS / f"{build.__name__}.ipynb"
        text = nbformat.writes(build()) + "\n"
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(path.name)
        else:
            path.parent.mkdir(exist_ok=True)
            path.write_text(text)
            print(f"wrote {path}")
    if stale:
        print(f"out of date: {stale}; run scripts/make_notebooks.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
