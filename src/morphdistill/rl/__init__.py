"""TD3 joint-training baseline (paper section 3, Fig. 3 left): one SB3 TD3 policy with a Global FC
actor trained on several bodies at once, every body a sub-environment of one vectorised env.

Light at import: stable-baselines3 and torch load when a run starts (`pip install -e ".[rl]"`).
"""

from morphdistill.rl.config import (
    TD3Config,
    TD3ConfigError,
    config_from_dict,
    config_to_dict,
    load_config,
)
from morphdistill.rl.plots import (
    CurveError,
    draw_td3_curves,
    mean_se,
    plot_td3_curves,
    read_curves,
)
from morphdistill.rl.run import (
    ACTOR_FILE,
    CONFIG_FILE,
    METRICS_FILE,
    TD3Result,
    TD3RunError,
    eval_seed,
    eval_steps,
    list_checkpoints,
    read_run,
    resume_td3,
    run_td3,
)

__all__ = [
    "ACTOR_FILE",
    "CONFIG_FILE",
    "METRICS_FILE",
    "CurveError",
    "TD3Config",
    "TD3ConfigError",
    "TD3Result",
    "TD3RunError",
    "config_from_dict",
    "config_to_dict",
    "draw_td3_curves",
    "eval_seed",
    "eval_steps",
    "list_checkpoints",
    "load_config",
    "mean_se",
    "plot_td3_curves",
    "read_curves",
    "read_run",
    "resume_td3",
    "run_td3",
]
