"""PACT (ACT plus an episode-phase token) as a LeRobot 0.4.4 policy plugin.

LeRobot imports this package at start-up (its name starts with ``lerobot_policy_``); importing the configuration
registers ``--policy.type=pact``, and LeRobot's factory then finds ``modeling_pact.PACTPolicy`` and
``processor_pact.make_pact_pre_post_processors`` by name.
"""

from lerobot_policy_pact.configuration_pact import PACTConfig
from lerobot_policy_pact.modeling_pact import PACTPolicy
from lerobot_policy_pact.processor_pact import make_pact_pre_post_processors

__all__ = ["PACTConfig", "PACTPolicy", "make_pact_pre_post_processors"]
