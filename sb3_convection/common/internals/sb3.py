"""The stable-baselines3 names this package relies on that SB3 does not document as public API.

Why each is needed:

* Algorithm hooks, overridden as SB3's own algorithms and sb3-contrib's do (``_setup_model``,
  ``_setup_learn``, ``_sample_action``, ``_store_transition``, ``_excluded_save_params``) and helpers
  they call (``_update_learning_rate``, ``_n_updates``, ``_vec_normalize_env``, ``_last_obs``,
  ``_wrap_env``): ConvTD3 and MADDPG are SB3 TD3 subclasses with recurrent collection, a block buffer and
  their own ``train``; SB3 offers no public hook for either.
* Policy construction (``_build``, ``_update_features_extractor``, ``_get_constructor_parameters``,
  ``_predict``, ``actor_kwargs``, ``critic_kwargs``): the recurrent and centralised policies build their own
  actor and critic from TD3Policy's arguments, as SB3's ``make_actor``/``make_critic`` do, and the recurrent
  policy's shared encoder leaves the actor's optimizer without the encoder that SB3's ``_build`` gives it.
* Buffers (``_normalize_obs``, ``_normalize_reward``): the sequence and block buffers normalise their
  samples as ``ReplayBuffer.sample`` does, with a ``VecNormalize``.
* VecEnv seeding (``_seeds``, ``_options``, ``_reset_seeds``, ``_reset_options``, ``_get_indices``): the
  batched VecEnvs follow ``DummyVecEnv``'s seed-then-reset protocol, which SB3 implements with these.
"""

from __future__ import annotations

from typing import Any

# where -> names; "where" is "module:Class" and the names are attributes of its instances (or the class)
PRIVATE_NAMES: dict[str, tuple[str, ...]] = {
    "stable_baselines3.td3:TD3": (
        "_setup_model",
        "_setup_learn",
        "_sample_action",
        "_store_transition",
        "_excluded_save_params",
        "_update_learning_rate",
        "_wrap_env",
        "_n_updates",
        "_vec_normalize_env",
        "_last_obs",
    ),
    "stable_baselines3.td3.policies:TD3Policy": (
        "_build",
        "_update_features_extractor",
        "_get_constructor_parameters",
        "_predict",
        "actor_kwargs",
        "critic_kwargs",
    ),
    "stable_baselines3.common.buffers:ReplayBuffer": ("_normalize_obs", "_normalize_reward"),
    "stable_baselines3.common.vec_env:DummyVecEnv": ("_seeds", "_options", "_reset_seeds", "_reset_options", "_get_indices"),
}


def setup_learn_resets_env(model: Any, reset_num_timesteps: bool) -> bool:
    """Whether ``model._setup_learn(..., reset_num_timesteps)``, about to run, resets the environments.

    SB3's ``BaseAlgorithm._setup_learn`` resets them under this condition and says so nowhere else; the
    recurrent states and MADDPG's global states must follow that reset.
    """
    return reset_num_timesteps or model._last_obs is None


def gradient_steps_done(model: Any) -> int:
    """Gradient steps taken so far (SB3's ``_n_updates``; 0 for an algorithm without one)."""
    return int(getattr(model, "_n_updates", 0))


__all__ = ["PRIVATE_NAMES", "gradient_steps_done", "setup_learn_resets_env"]
