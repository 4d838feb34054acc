"""A client of the terrain perception pipeline's shared memory for Python programs, on
iceoryx2's official Python binding (`pip install iceoryx2==0.10.0`, the version the pipeline
links). It implements docs/interface.md, contract 2, and nothing else.
"""

from .messages import (
    END_CUT_SHORT,
    END_DURATION,
    END_SOURCE_END,
    END_SOURCE_FAILED,
    END_STOPPED,
    MAX_CHANNELS,
    MAX_CLASSES,
    MAX_MODALITIES,
    EndOfStream,
    GroundTruth,
    ModelId,
    Prediction,
    PredictionsEnd,
    SensorSample,
)
from .transport import (
    CONTRACT_KEY,
    CONTRACT_VERSION,
    LIVE_PREDICTION_TOPIC,
    PREDICTION_TOPIC,
    SENSOR_TOPIC,
    Reader,
    Writer,
    monotonic_ns,
    node,
)

__all__ = [
    "END_CUT_SHORT",
    "END_DURATION",
    "END_SOURCE_END",
    "END_SOURCE_FAILED",
    "END_STOPPED",
    "MAX_CHANNELS",
    "MAX_CLASSES",
    "MAX_MODALITIES",
    "EndOfStream",
    "GroundTruth",
    "ModelId",
    "Prediction",
    "PredictionsEnd",
    "SensorSample",
    "CONTRACT_KEY",
    "CONTRACT_VERSION",
    "LIVE_PREDICTION_TOPIC",
    "PREDICTION_TOPIC",
    "SENSOR_TOPIC",
    "Reader",
    "Writer",
    "monotonic_ns",
    "node",
]
