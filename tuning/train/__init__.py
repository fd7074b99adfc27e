"""``follow-train``: learn gain scheduling with stable-baselines3 (PPO, or SAC with ``--algo``).

The env's action is the set of gain curves ``k_x(d), k_y(d), k_rz(d)`` (docs/design.md
§4.5); a policy that changes it at every control step schedules the patent's potential-field
gains with the situation, where the Optuna tuner finds one fixed set. Run
``follow-train --help`` for every option and its default. A run:

1. reads the YAML config (``--config``, merged over the defaults of :class:`TrainConfig`, the
   same values as ``configs/train/ppo.yaml``), then the command-line flags and
   ``--set KEY=VALUE`` overrides; checks everything (keys, values, env id and kwargs,
   algorithm options) before any process starts, and stops with one error line and exit code
   2 if something is wrong;
2. trains on ``n_envs`` sub-envs of the **train** split (the native vector env, or
   ``SubprocVecEnv`` / ``DummyVecEnv``), optionally behind ``VecNormalize``;
3. every ``eval.freq`` steps scores the policy on fixed **validation** scenarios with
   :func:`follow_env.evaluation.run_episodes`, keeps the best one in ``OUT/best/``, and every
   ``checkpoint.freq`` steps writes ``OUT/checkpoints/step_NNNNNNNNN/`` atomically (temporary
   folder, then one rename: a SIGKILL never leaves a half-written checkpoint that
   ``--resume`` would load);
4. saves ``model.zip`` and ``vecnormalize.pkl`` into ``OUT``, then evaluates the final and the
   best policy and the template (default) curves on the same validation scenarios with
   :mod:`follow_env.evaluation` (``evaluation.json``) and plots the learning curve.

``--resume OUT`` (or a checkpoint folder) continues the same run: the model's timestep
counter, optimiser state, normaliser statistics (and SAC's replay buffer) come from the
checkpoint and training goes on to ``total_timesteps``.

Exit codes (:class:`tuning.cli.ExitCode`): 0 done, 1 unexpected error, 2 bad config, option
or checkpoint, 130 interrupted (a checkpoint of the current state was written;
``--resume OUT`` continues).

The modules, one job each:

=====================  =====================================================================
``config``              :class:`TrainConfig` and its parts, :func:`config_from_mapping`
``envs``                the training VecEnv, the evaluation vector env, the template action
``model``               algorithm options, a new model, saving, restoring a checkpoint
``callbacks``           episode log, periodic validation (best model), atomic checkpoints
``final_eval``          the evaluation after training (``evaluation.json``)
``learning_curve``      ``learning_curve.png``
``folders``             the run folder, ``--resume`` targets
``run``                 one run, new or resumed (:func:`~tuning.train.run.run_training`)
``cli``                 the command line and :func:`main`
=====================  =====================================================================
"""

from tuning.cli import EXIT_CONFIG, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from tuning.train.callbacks import (
    EPISODE_COLUMNS,
    EVAL_COLUMNS,
    AtomicCheckpointCallback,
    EpisodeLogCallback,
    ValidationCallback,
    truncate_csv,
)
from tuning.train.cli import FLAG_KEYS, PROG, build_parser, main, resolve_config
from tuning.train.config import (
    PPO_DEFAULTS,
    SAC_DEFAULTS,
    CheckpointConfig,
    EvalConfig,
    FinalEvalConfig,
    NormalizeConfig,
    TrainConfig,
    config_from_mapping,
)
from tuning.train.envs import build_train_env, make_env, make_eval_envs, template_action
from tuning.train.final_eval import final_evaluation, format_table
from tuning.train.learning_curve import plot_learning_curve
from tuning.train.run import run_training

__all__ = [
    "EPISODE_COLUMNS",
    "EVAL_COLUMNS",
    "EXIT_CONFIG",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "FLAG_KEYS",
    "PPO_DEFAULTS",
    "PROG",
    "SAC_DEFAULTS",
    "AtomicCheckpointCallback",
    "CheckpointConfig",
    "EpisodeLogCallback",
    "EvalConfig",
    "FinalEvalConfig",
    "NormalizeConfig",
    "TrainConfig",
    "ValidationCallback",
    "build_parser",
    "build_train_env",
    "config_from_mapping",
    "final_evaluation",
    "format_table",
    "main",
    "make_env",
    "make_eval_envs",
    "plot_learning_curve",
    "resolve_config",
    "run_training",
    "template_action",
    "truncate_csv",
]
