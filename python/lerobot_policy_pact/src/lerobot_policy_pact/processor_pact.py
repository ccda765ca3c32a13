"""PACT's pre/post-processors: ACT's pipeline (rename, batch, device, normalise / unnormalise, back to CPU).

The phase needs no processor step: in training the policy derives it from ``frame_index`` or from ``index`` and
``episode_index`` (the pipeline keeps those), at inference from its step counter. Because ``PACTConfig`` is an
``ACTConfig``, LeRobot's factory builds this same pipeline through ``make_act_pre_post_processors``; this module is
what the plugin convention (``processor_<type>.make_<type>_pre_post_processors``) names, and what the plugin's
tests call. The saved files are LeRobot's (``policy_preprocessor.json``, ``policy_postprocessor.json`` and the
normaliser statistics), the same files pact reads and writes.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.policies.act.processor_act import make_act_pre_post_processors
from lerobot.processor import PolicyAction, PolicyProcessorPipeline

from lerobot_policy_pact.configuration_pact import PACTConfig


def make_pact_pre_post_processors(
    config: PACTConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """The (preprocessor, postprocessor) pair of a PACT policy, normalising with ``dataset_stats``."""
    return make_act_pre_post_processors(config, dataset_stats=dataset_stats)
