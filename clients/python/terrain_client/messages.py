"""The contract's payloads as ctypes structures (docs/interface.md, contract 2).

iceoryx2 compares a payload's type name, size and alignment when a port connects: each
structure names itself with `type_name()` as the Rust type does, and the layouts are those of
`clients/c/terrain.h`, which a test compares with the Rust types.
"""

import ctypes

MAX_CHANNELS = 24
MAX_CLASSES = 16
MAX_MODALITIES = 8
MAX_STREAMS = 64

NO_CONTACT = 0xFFFFFFFF
NO_TERRAIN = 0xFFFF

# Why a stream ended (EndOfStream.end_reason).
END_SOURCE_END = 0  # the source had no more readings
END_DURATION = 1  # the run's duration was reached
END_STOPPED = 2  # a stop request (SIGINT, SIGTERM)
END_CUT_SHORT = 3  # the source was cut short or damaged
END_SOURCE_FAILED = 4  # the source failed


class GroundTruth(ctypes.Structure):
    """Evaluation-only truth; `UNKNOWN` when a writer has none."""

    _fields_ = [
        ("contact", ctypes.c_uint32),
        ("terrain", ctypes.c_uint16),
        ("in_stance", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8),
    ]

    @staticmethod
    def type_name() -> str:
        return "terrain::GroundTruth"

    @classmethod
    def unknown(cls) -> "GroundTruth":
        return cls(NO_CONTACT, NO_TERRAIN, 0, 0)


class SensorSample(ctypes.Structure):
    """One reading of one stream, on terrain/samples."""

    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("sensor_time_ns", ctypes.c_uint64),
        ("publish_time_ns", ctypes.c_uint64),
        ("publisher_run", ctypes.c_uint64),
        ("stream_id", ctypes.c_uint32),
        ("channel_count", ctypes.c_uint32),
        ("values", ctypes.c_float * MAX_CHANNELS),
        ("evaluation_truth", GroundTruth),
    ]

    @staticmethod
    def type_name() -> str:
        return "terrain::SensorSample"


class EndOfStream(ctypes.Structure):
    """A stream's end, from its writer, on terrain/samples/end."""

    _fields_ = [
        ("samples_sent", ctypes.c_uint64),
        ("samples_unheard", ctypes.c_uint64),
        ("contacts_announced", ctypes.c_uint64),
        ("publish_time_ns", ctypes.c_uint64),
        ("publisher_run", ctypes.c_uint64),
        ("stream_id", ctypes.c_uint32),
        ("stream_count", ctypes.c_uint32),
        ("ticks_replayed", ctypes.c_uint64),
        ("source_ticks", ctypes.c_uint64),
        ("end_reason", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "terrain::EndOfStream"


class ModelId(ctypes.Structure):
    _fields_ = [("digest", ctypes.c_uint64), ("name", ctypes.c_uint8 * 32)]

    def text(self) -> str:
        return bytes(self.name).split(b"\0", 1)[0].decode("utf-8", "replace")


class Prediction(ctypes.Structure):
    """The classifier's decision for one window."""

    _fields_ = [
        ("window_sequence", ctypes.c_uint64),
        ("first_sample_sequence", ctypes.c_uint64),
        ("last_sample_sequence", ctypes.c_uint64),
        ("last_sample_publish_ns", ctypes.c_uint64),
        ("last_sample_receive_ns", ctypes.c_uint64),
        ("inference_start_ns", ctypes.c_uint64),
        ("inference_end_ns", ctypes.c_uint64),
        ("publish_time_ns", ctypes.c_uint64),
        ("publisher_run", ctypes.c_uint64),
        ("classifier_run", ctypes.c_uint64),
        ("model", ModelId),
        ("stream_id", ctypes.c_uint32),
        ("class_index", ctypes.c_uint16),
        ("class_count", ctypes.c_uint16),
        ("evaluation_truth", GroundTruth),
        ("probabilities", ctypes.c_float * MAX_CLASSES),
        ("modality_weights", ctypes.c_float * MAX_MODALITIES),
        ("engine", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "terrain::Prediction"


class PredictionsEnd(ctypes.Structure):
    """A stream's end, from the classifier, with its counts."""

    _fields_ = [
        ("stream", EndOfStream),
        ("classifier_run", ctypes.c_uint64),
        ("samples_received", ctypes.c_uint64),
        ("samples_missing", ctypes.c_uint64),
        ("windows_published", ctypes.c_uint64),
        ("windows_discarded", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "terrain::PredictionsEnd"


# The sizes docs/interface.md gives: a mirror that differs is refused by iceoryx2 anyway,
# but here it fails at import, with the type named.
for _type, _size in [
    (GroundTruth, 8),
    (SensorSample, 144),
    (EndOfStream, 72),
    (ModelId, 40),
    (Prediction, 240),
    (PredictionsEnd, 112),
]:
    assert ctypes.sizeof(_type) == _size, f"{_type.__name__}: {ctypes.sizeof(_type)} bytes, expected {_size}"
