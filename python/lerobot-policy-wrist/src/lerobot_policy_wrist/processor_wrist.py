"""Processors of the ``wrist`` policy type: no normalisation (the blob carries its own).

The pre-processor only renames, adds the batch dimension and keeps tensors on the CPU; the
post-processor only moves the action to the CPU. LeRobot's normaliser would apply the dataset
statistics a second time, so it is left out, whatever processor files a folder holds.
"""

from lerobot.processor import AddBatchDimensionProcessorStep, DeviceProcessorStep, RenameObservationsProcessorStep
from lerobot.processor.factory import make_policy_processor_pipelines

from .configuration_wrist import WristConfig


def make_wrist_pre_post_processors(config: WristConfig, dataset_stats=None):
    """(pre, post) pipelines for a wrist policy; ``dataset_stats`` is ignored (the blob has them)."""
    return make_policy_processor_pipelines(
        input_steps=[
            RenameObservationsProcessorStep(rename_map={}),
            AddBatchDimensionProcessorStep(),
            DeviceProcessorStep(device="cpu"),
        ],
        output_steps=[DeviceProcessorStep(device="cpu")],
    )


def make_wrist_pre_post_processors_from_pretrained(config: WristConfig, pretrained_path=None, **kwargs):
    """The same pipelines for a saved folder (LeRobot asks this first; the rename map of
    ``preprocessor_overrides`` is honoured, the device is always the CPU)."""
    pre, post = make_wrist_pre_post_processors(config)
    overrides = kwargs.get("preprocessor_overrides") or {}
    rename = (overrides.get("rename_observations_processor") or {}).get("rename_map")
    if rename:
        pre.steps[0] = RenameObservationsProcessorStep(rename_map=dict(rename))
    return pre, post
