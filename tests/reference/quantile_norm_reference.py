"""Reference values of LeRobot's QUANTILES and QUANTILE10 normalisation.

Runs LeRobot's own NormalizerProcessorStep (state, environment state, image) and
UnnormalizerProcessorStep (action) on a few fixed vectors and statistics, in float32, and prints
the results as Rust f32 literals (the shortest decimal that reads back as the same float32).
The numbers are pasted into runtime/src/normalize.rs (`lerobot_quantile_reference`).

    $LEROBOT_PYTHON tests/reference/quantile_norm_reference.py   (lerobot 0.6.1)

Statistics include a dimension whose two quantiles are equal (LeRobot then divides by eps).

    $LEROBOT_PYTHON tests/reference/quantile_norm_reference.py --normalize-processor \
        <lerobot 0.7.1>/lerobot/processor/normalize_processor.py

runs another release's normalize_processor.py (loaded in place of the installed one, on the
installed release's pipeline and types) on the same inputs; 0.7.1's prints the same numbers.
"""

import argparse
import importlib.util
import sys

import numpy as np
import torch

import lerobot
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.processor.converters import create_transition
from lerobot.processor.pipeline import ProcessorStepRegistry

ap = argparse.ArgumentParser()
ap.add_argument("--normalize-processor", help="another release's normalize_processor.py")
args = ap.parse_args()
if args.normalize_processor:
    import lerobot.processor.normalize_processor  # noqa: F401  (registers the installed steps)

    for name in ("normalizer_processor", "unnormalizer_processor"):
        ProcessorStepRegistry._registry.pop(name, None)
    spec = importlib.util.spec_from_file_location(
        "lerobot.processor._normalize_processor_alt", args.normalize_processor
    )
    npmod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = npmod  # dataclasses look the module up
    spec.loader.exec_module(npmod)
else:
    import lerobot.processor.normalize_processor as npmod
NormalizerProcessorStep = npmod.NormalizerProcessorStep
UnnormalizerProcessorStep = npmod.UnnormalizerProcessorStep
from lerobot.lerobot_types import TransitionKey

F32 = np.float32

# Per-element statistics: dimension 2 has equal quantiles (denominator 0 → eps).
LOW = {"q01": [12.5, -3.0, 7.0], "q10": [40.25, -1.5, 7.0]}
HIGH = {"q99": [498.75, 4.0, 7.0], "q90": [460.0, 2.25, 7.0]}
STATE_X = [[12.5, 0.0, 7.0], [255.0, -3.5, 7.25], [498.75, 4.0, 6.5], [600.0, 1.0, 7.0]]
# Normalised actions in and around [-1, 1].
ACTION_X = [[-1.0, 0.0, 1.0], [0.25, -0.75, 0.5], [1.5, -1.25, -0.125]]
# Per-channel image statistics (shape (3, 1, 1), as LeRobot stores them) and pixel values.
IMG_LOW = {"q01": [0.0625, 0.125, 0.5], "q10": [0.1, 0.2, 0.5]}
IMG_HIGH = {"q99": [0.9375, 0.875, 0.5], "q90": [0.8, 0.7, 0.5]}
IMG_X = [0.0, 0.25, 0.5019608, 1.0]


def lit(x):
    # str() of a numpy float32: the shortest decimal that reads back as the same float32
    return ", ".join(str(v) for v in np.asarray(x, dtype=F32).reshape(-1))


def run(mode: NormalizationMode, lo: str, hi: str):
    features = {
        "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(3,)),
        "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(3,)),
        "observation.image": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 1, 4)),
        "action": PolicyFeature(type=FeatureType.ACTION, shape=(3,)),
    }
    norm_map = {
        FeatureType.STATE: mode,
        FeatureType.ENV: mode,
        FeatureType.VISUAL: mode,
        FeatureType.ACTION: mode,
    }
    vec = {lo: np.array(LOW[lo], dtype=F32), hi: np.array(HIGH[hi], dtype=F32)}
    img = {
        lo: np.array(IMG_LOW[lo], dtype=F32).reshape(3, 1, 1),
        hi: np.array(IMG_HIGH[hi], dtype=F32).reshape(3, 1, 1),
    }
    stats = {
        "observation.state": vec,
        "observation.environment_state": vec,
        "observation.image": img,
        "action": vec,
    }
    pre = NormalizerProcessorStep(features=features, norm_map=norm_map, stats=stats)
    post = UnnormalizerProcessorStep(features=features, norm_map=norm_map, stats=stats)
    state = torch.tensor(STATE_X, dtype=torch.float32)
    image = torch.tensor([IMG_X] * 3, dtype=torch.float32).reshape(1, 3, 1, 4)
    obs = {
        "observation.state": state,
        "observation.environment_state": state.clone(),
        "observation.image": image,
    }
    out = pre(create_transition(observation=obs))[TransitionKey.OBSERVATION]
    act = post(create_transition(action=torch.tensor(ACTION_X, dtype=torch.float32)))[
        TransitionKey.ACTION
    ]
    name = mode.value
    print(f"// {name}: normalise state (rows of STATE_X)")
    print(f"{name}_STATE = [{lit(out['observation.state'])}]")
    print(f"{name}_ENV = [{lit(out['observation.environment_state'])}]")
    print(f"// {name}: normalise image (channel-major, IMG_X per channel)")
    print(f"{name}_IMAGE = [{lit(out['observation.image'])}]")
    print(f"// {name}: unnormalise action (rows of ACTION_X)")
    print(f"{name}_ACTION = [{lit(act)}]")


src = args.normalize_processor or "installed normalize_processor.py"
print(f"// lerobot {lerobot.__version__} ({src}), torch {torch.__version__}, numpy {np.__version__}")
print(f"// eps {NormalizerProcessorStep(features={}, norm_map={}).eps}")
run(NormalizationMode.QUANTILES, "q01", "q99")
run(NormalizationMode.QUANTILE10, "q10", "q90")
