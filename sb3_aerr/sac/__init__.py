from sb3_aerr.sac.baseline import SharedCnnSACPolicy
from sb3_aerr.sac.policies import AERRPolicy
from sb3_aerr.sac.sac import SAC

__all__ = ["SAC", "AERRPolicy", "SharedCnnSACPolicy"]
