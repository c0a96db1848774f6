"""The seven stages of the reproduction: a protocol's trials, the models they load, the tables
(docs/design.md §9, *Reproduction*).

:data:`STAGES` (:func:`get_stage`, in :mod:`~dppt.reproduce.stages.registry`) holds one
:class:`Stage` per protocol of :mod:`dppt.protocols`, each in the module named after its
notebook: ``behavior_models`` (a trial per VAE), ``perception`` (per training-set variant),
``reaching`` (per algorithm, variant, reward type and trial, plus Table I's reference rows),
``robot_tasks`` (per Table II run, data-efficiency run and diagnosis measurement), ``regimes``
(per robot and reaching cell), ``draws`` (per training draw's layer trials and headline runs)
and ``behavior_study`` (per behaviour model's measures, reaching trial and reaching factor).
:mod:`~dppt.reproduce.stages.base` holds what they share (the hooks, the writers, the trial code
fingerprint), :mod:`~dppt.reproduce.stages.models` the models they load by key.
"""

from dppt.reproduce.stages.base import (
    ALGORITHM_MODULES,
    PEERS_MODULE,
    Stage,
    StageOutput,
    base_provenance,
    manifest,
    sweep_key,
    text_writer,
    trial_code,
    write_config,
    write_provenance,
)
from dppt.reproduce.stages.behavior_models import BehaviorStage
from dppt.reproduce.stages.behavior_study import BehaviorStudyStage
from dppt.reproduce.stages.draws import DrawsStage
from dppt.reproduce.stages.models import perception_dependency, train_vaes, vae_file, vae_key
from dppt.reproduce.stages.perception import PerceptionStage
from dppt.reproduce.stages.reaching import ReachingStage, table1_text
from dppt.reproduce.stages.regimes import RegimesStage
from dppt.reproduce.stages.registry import STAGES, get_stage
from dppt.reproduce.stages.robot_tasks import RobotTasksStage, observed_duration

__all__ = ["ALGORITHM_MODULES", "PEERS_MODULE", "STAGES", "BehaviorStage", "BehaviorStudyStage",
           "DrawsStage", "PerceptionStage", "ReachingStage", "RegimesStage", "RobotTasksStage",
           "Stage", "StageOutput", "base_provenance", "get_stage", "manifest",
           "observed_duration", "perception_dependency", "sweep_key", "table1_text",
           "text_writer", "train_vaes", "trial_code", "vae_file", "vae_key", "write_config",
           "write_provenance"]
