"""SB3 pieces shared by the algorithms."""

from sb3_convection.common.supersuit import SuperSuitVecEnv, make_supersuit_vec_env

__all__ = ["SuperSuitVecEnv", "make_supersuit_vec_env"]
