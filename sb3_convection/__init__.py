"""sb3_convection: deep reinforcement learning control of buoyancy-driven convection.

The algorithms are importable from here, as sb3-contrib's are (``from sb3_convection import ConvTD3, MADDPG``);
their policies from their modules (``sb3_convection.conv_td3.CnnGruPolicy``, ``sb3_convection.maddpg.CnnPolicy``).
"""

import gymnasium as gym

from sb3_convection import conv_td3, maddpg
from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import DDC_SMALL_TASK, DDC_TASK, SMALL_GRID
from sb3_convection.maddpg import MADDPG
from sb3_convection.version import __version__

# registered on import, like gymnasium's own environments; every parameter stays a gym.make keyword
_ENVIRONMENTS = (
    ("sb3_convection/RBC-v0", {}),
    ("sb3_convection/RBCSmall-v0", SMALL_GRID),
    ("sb3_convection/DDC-v0", DDC_TASK),
    ("sb3_convection/DDCSmall-v0", DDC_SMALL_TASK),
)
for _env_id, _kwargs in _ENVIRONMENTS:
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point="sb3_convection.envs.rbc_env:RBCEnv", kwargs=dict(_kwargs))

__all__ = ["MADDPG", "ConvTD3", "__version__", "conv_td3", "maddpg"]
