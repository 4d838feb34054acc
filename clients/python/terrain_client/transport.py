"""The contract's services on iceoryx2's official Python binding (docs/interface.md).

`Reader` takes predictions (the lossy live topic by default, or the lossless one as a reader
the run declared); `Writer` writes readings into terrain/samples for the classifier, with the
handshake. Both open every service with the contract's settings and version attribute.
"""

import ctypes
import time
from dataclasses import dataclass
from typing import Iterator, Optional, Tuple, Type

import iceoryx2 as iox2

from .messages import EndOfStream, Prediction, PredictionsEnd, SensorSample

CONTRACT_KEY = "terrain.contract"
CONTRACT_VERSION = "2"

DATA_EVENT = 0
END_EVENT = 1
HELLO_EVENT = 2

END_BUFFER = 64
MAX_BORROWED = 2
MAX_WRITERS = 1
MAX_NOTIFIERS = 2


@dataclass(frozen=True)
class Topic:
    name: str
    end_name: str
    reader_buffer: int
    lossy: bool
    max_readers: int
    history: int

    @property
    def max_nodes(self) -> int:
        return self.max_readers + 2 * MAX_WRITERS + 2


SENSOR_TOPIC = Topic("terrain/samples", "terrain/samples/end", 1024, False, 4, 0)
PREDICTION_TOPIC = Topic("terrain/predictions", "terrain/predictions/end", 256, False, 8, 0)
LIVE_PREDICTION_TOPIC = Topic(
    "terrain/predictions/live", "terrain/predictions/live/end", 1024, True, 16, 1024
)


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC in nanoseconds, the clock of every timestamp of the contract."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def node(prefix: str, name: str) -> "iox2.Node":
    """A node on the run's prefix. Name it after what it is (not publisher, classifier,
    recorder or bridge: those names are the pipeline's own)."""
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(prefix)
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(name))
        .config(config)
        .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
        .create(iox2.ServiceType.Ipc)
    )


def _verifier() -> "iox2.AttributeVerifier":
    return iox2.AttributeVerifier.new().require(
        iox2.AttributeKey.new(CONTRACT_KEY), iox2.AttributeValue.new(CONTRACT_VERSION)
    )


def _messages(node, name: str, payload: Type[ctypes.Structure], topic: Topic, buffer: int, history: int):
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .enable_safe_overflow(topic.lossy)
        .history_size(history)
        .subscriber_max_buffer_size(buffer)
        .subscriber_max_borrowed_samples(MAX_BORROWED)
        .max_publishers(MAX_WRITERS)
        .max_subscribers(topic.max_readers)
        .max_nodes(topic.max_nodes)
        .open_or_create_with_attributes(_verifier())
    )


def _events(node, name: str, notifiers: int, listeners: int, nodes: int):
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_notifiers(notifiers)
        .max_listeners(listeners)
        .max_nodes(nodes)
        .open_or_create_with_attributes(_verifier())
    )


class _Services:
    def __init__(self, node, topic: Topic, message: Type[ctypes.Structure], end: Type[ctypes.Structure]):
        self.topic = topic
        self.messages = _messages(node, topic.name, message, topic, topic.reader_buffer, topic.history)
        self.ends = _messages(node, topic.end_name, end, topic, END_BUFFER, 0)
        self.events = _events(node, topic.name, MAX_NOTIFIERS, topic.max_readers, topic.max_nodes)
        self.ready = None
        if not topic.lossy:
            self.ready = _events(node, topic.name + "/ready", topic.max_readers, MAX_NOTIFIERS, topic.max_nodes)


class Reader:
    """Predictions and ends of stream, from the live topic (`declared=False`) or as a declared
    reader of the lossless one, which answers the classifier's hello."""

    def __init__(self, node, declared: bool = False):
        self.node = node
        topic = PREDICTION_TOPIC if declared else LIVE_PREDICTION_TOPIC
        self._services = _Services(node, topic, Prediction, PredictionsEnd)
        # The listener first: a hello that comes meanwhile waits in it.
        self._listener = self._services.events.listener_builder().create()
        self._messages = self._services.messages.subscriber_builder().create()
        self._ends = self._services.ends.subscriber_builder().create()
        self._ready = None
        if self._services.ready is not None:
            self._ready = self._services.ready.notifier_builder().create()

    def wait(self, timeout_s: float) -> bool:
        """Waits for the writer's events; answers a hello. Returns whether one came."""
        events = self._listener.timed_wait(iox2.Duration.from_secs_f64(timeout_s))
        ids = [event.id.as_value for event in events]
        if HELLO_EVENT in ids and self._ready is not None:
            # Attaches both subscribers to the new writer, then answers.
            self._messages.has_samples()
            self._ends.has_samples()
            self._ready.notify()
        return bool(ids)

    def predictions(self) -> Iterator[Prediction]:
        """Every prediction waiting, copied out of shared memory."""
        while True:
            sample = self._messages.receive()
            if sample is None:
                return
            yield Prediction.from_buffer_copy(sample.payload().contents)

    def ends(self) -> Iterator[PredictionsEnd]:
        """Every end of stream waiting; read after `predictions`."""
        while True:
            sample = self._ends.receive()
            if sample is None:
                return
            yield PredictionsEnd.from_buffer_copy(sample.payload().contents)


class Writer:
    """The one writer of terrain/samples: waits for its readers, then sends readings."""

    def __init__(self, node):
        self.node = node
        self._services = _Services(node, SENSOR_TOPIC, SensorSample, EndOfStream)
        strategy = iox2.BackpressureStrategy.RetryUntilDelivered
        self._messages = self._services.messages.publisher_builder().backpressure_strategy(strategy).create()
        self._ends = self._services.ends.publisher_builder().backpressure_strategy(strategy).create()
        self._notifier = self._services.events.notifier_builder().create()
        self._ready = self._services.ready.listener_builder().create()

    def wait_for_readers(self, readers: int = 1, timeout_s: Optional[float] = None) -> None:
        """The handshake: returns once `readers` readers answered the hello."""
        started = time.monotonic()
        answered = 0
        while answered < readers:
            if timeout_s is not None and time.monotonic() - started > timeout_s:
                raise TimeoutError(f"no reader of {SENSOR_TOPIC.name!r} answered within {timeout_s} s")
            if self._services.messages.dynamic_config.number_of_subscribers < readers:
                time.sleep(0.002)
                continue
            self._messages.update_connections()
            self._notifier.notify_with_custom_event_id(iox2.EventId.new(HELLO_EVENT))
            answered += len(self._ready.timed_wait(iox2.Duration.from_millis(50)))

    def send(self, sample: SensorSample) -> None:
        """Sends one reading (a full reader makes it wait); call `notify` after a burst."""
        self._messages.send_copy(sample)

    def notify(self) -> None:
        self._notifier.notify_with_custom_event_id(iox2.EventId.new(DATA_EVENT))

    def send_end(self, end: EndOfStream) -> None:
        self._ends.send_copy(end)
        self._notifier.notify_with_custom_event_id(iox2.EventId.new(END_EVENT))
