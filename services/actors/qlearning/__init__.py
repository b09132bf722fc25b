"""Online Q-learning on board the actor, for the cube snake (the seed "Learning Biomimetic
Locomotion through Online Machine Learning"): tabular Q-learning, Q-learning over iFDD
features, and the random baseline.

Each algorithm is one module, readable top to bottom; all share :class:`QLearningSettings` (the
seed's gamma 0.5 and epsilon 0.05) and the small :class:`OnlineAgent` interface the actor loop
drives: ``act(obs)`` then ``update(obs, action, reward, next_obs)`` once per 0.2 s iteration.
"""

from seasnake.services.actors.qlearning.agent import OnlineAgent, make_agent
from seasnake.services.actors.qlearning.ifdd import IFDDQLearning
from seasnake.services.actors.qlearning.random_policy import RandomPolicy
from seasnake.services.actors.qlearning.settings import POLICIES, QLearningSettings
from seasnake.services.actors.qlearning.tabular import TabularQLearning

__all__ = [
    "POLICIES",
    "IFDDQLearning",
    "OnlineAgent",
    "QLearningSettings",
    "RandomPolicy",
    "TabularQLearning",
    "make_agent",
]
