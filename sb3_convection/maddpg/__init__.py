from sb3_convection.maddpg.maddpg import MADDPG
from sb3_convection.maddpg.policies import CnnGruPolicy, CnnPolicy, MlpPolicy

__all__ = ["MADDPG", "CnnGruPolicy", "CnnPolicy", "MlpPolicy"]
