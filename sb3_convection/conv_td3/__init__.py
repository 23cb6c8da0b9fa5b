from sb3_convection.conv_td3.conv_td3 import ConvTD3
from sb3_convection.conv_td3.policies import CnnGruPolicy, CnnPolicy, MlpGruPolicy, MlpPolicy

__all__ = ["CnnGruPolicy", "CnnPolicy", "ConvTD3", "MlpGruPolicy", "MlpPolicy"]
