"""Publish vibration samples to rotorwatch through iceoryx2 shared memory.

A DAQ loop in Python (NI-DAQmx, MCC, a sound card) hands each block of samples to
``FramePublisher.publish`` as a numpy array; the daemon (``rotorwatch serve``) subscribes
to the stream and analyses it. The frames follow rotorwatch's frame ABI version 1
(``src/ingest/frame.rs``):

- service ``rotorwatch/<stream>``, publish-subscribe, payload a slice of ``f32`` (the type
  name ``f32``), user header ``rotorwatch::FrameHeaderV1`` (56 bytes, alignment 8);
- the payload is planar: all samples of channel 0, then channel 1, ...;
- the event service ``rotorwatch/<stream>/ready`` is notified after every frame (the daemon
  also polls, so a lost wake-up costs only latency).

Command line: ``rotorwatch-publish --stream fan1 --npy block.npy --rate 25600`` replays a
``.npy`` array of shape (channels, samples) (or (samples,) for one channel).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import sys
import time
from typing import Optional

import iceoryx2 as iox2
import numpy as np

#: The frame ABI version this module writes.
FRAME_ABI_VERSION = 1
#: ``flags`` bit 0: ``shaft_speed_hz`` holds a tachometer reading.
FLAG_SHAFT_SPEED_VALID = 1
#: Frames a daemon's subscriber buffers (the service settings must match the daemon's).
SUBSCRIBER_BUFFER_FRAMES = 256
#: How long a publisher stays after its last frame, s.
LINGER_S = 0.5


class FrameHeader(ctypes.Structure):
    """The iceoryx2 user header of every frame: ABI v1, 56 bytes, no padding."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("channel_count", ctypes.c_uint32),
        ("samples_per_channel", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("sample_rate_hz", ctypes.c_double),
        ("seq", ctypes.c_uint64),
        ("first_sample_index", ctypes.c_uint64),
        ("timestamp_ns", ctypes.c_uint64),
        ("shaft_speed_hz", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        """The name the daemon registers the header under."""
        return "rotorwatch::FrameHeaderV1"


assert ctypes.sizeof(FrameHeader) == 56 and ctypes.alignment(FrameHeader) == 8


class FramePublisher:
    """One stream's publisher: frames of ``channel_count`` channels at ``sample_rate_hz``.

    ``block`` chooses what happens when a subscriber's buffer is full: wait until it
    takes the frame (for replaying a file as fast as the daemon reads it), or drop the
    frame for that subscriber (a live DAQ must not stall; the daemon counts the gap).
    """

    def __init__(
        self,
        stream: str,
        channel_count: int,
        sample_rate_hz: float,
        max_samples_per_channel: int = 4096,
        block: bool = False,
    ) -> None:
        if channel_count < 1 or not sample_rate_hz > 0:
            raise ValueError("channel_count must be at least 1 and sample_rate_hz positive")
        self.channel_count = channel_count
        self.sample_rate_hz = float(sample_rate_hz)
        self.seq = 0
        self.next_sample = 0
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self._node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"rotorwatch-py-publisher-{stream}"))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        # The settings of the daemon's side (src/ingest/shm.rs): open_or_create must agree.
        self._service = (
            self._node.service_builder(iox2.ServiceName.new(f"rotorwatch/{stream}"))
            .publish_subscribe(iox2.Slice[ctypes.c_float])
            .user_header(FrameHeader)
            .enable_safe_overflow(False)
            .history_size(0)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER_FRAMES)
            .open_or_create()
        )
        self._publisher = (
            self._service.publisher_builder()
            .initial_max_slice_len(channel_count * max_samples_per_channel)
            .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
            .backpressure_strategy(
                iox2.BackpressureStrategy.RetryUntilDelivered
                if block
                else iox2.BackpressureStrategy.DiscardData
            )
            .create()
        )
        ready = (
            self._node.service_builder(iox2.ServiceName.new(f"rotorwatch/{stream}/ready"))
            .event()
            .open_or_create()
        )
        self._ready = ready
        self._notifier = ready.notifier_builder().create()

    def subscribers(self) -> int:
        """Subscribers registered on the stream (the daemon is one)."""
        return self._service.dynamic_config.number_of_subscribers

    def wait_for_subscriber(self, timeout_s: float) -> bool:
        """Waits up to ``timeout_s`` for a subscriber; frames sent before one is there are
        lost. Returns whether one is."""
        t0 = time.monotonic()
        while self.subscribers() == 0:
            if time.monotonic() - t0 > timeout_s:
                return False
            time.sleep(0.01)
        self._publisher.update_connections()
        self._notifier.notify()
        # A subscriber opens its end of the connection when it next receives.
        time.sleep(0.2)
        return True

    def publish(
        self,
        block: np.ndarray,
        shaft_speed_hz: Optional[float] = None,
        timestamp_ns: Optional[int] = None,
    ) -> int:
        """Sends one frame: ``block`` of shape (channels, samples) — or (samples,) for one
        channel — in the sensor's unit (the daemon's config scales it). Returns the
        number of subscribers it reached."""
        data = np.asarray(block, dtype=np.float32)
        if data.ndim == 1:
            data = data[np.newaxis, :]
        if data.ndim != 2 or data.shape[0] != self.channel_count or data.shape[1] == 0:
            raise ValueError(
                f"a block must have shape ({self.channel_count}, samples), not {data.shape}"
            )
        data = np.ascontiguousarray(data)
        n = data.shape[1]
        header = FrameHeader(
            version=FRAME_ABI_VERSION,
            channel_count=self.channel_count,
            samples_per_channel=n,
            flags=FLAG_SHAFT_SPEED_VALID if shaft_speed_hz is not None else 0,
            sample_rate_hz=self.sample_rate_hz,
            seq=self.seq,
            first_sample_index=self.next_sample,
            timestamp_ns=time.time_ns() if timestamp_ns is None else timestamp_ns,
            shaft_speed_hz=shaft_speed_hz if shaft_speed_hz is not None else 0.0,
        )
        sample = self._publisher.loan_slice_uninit(data.size)
        ctypes.memmove(sample.user_header_ptr, ctypes.byref(header), ctypes.sizeof(header))
        ctypes.memmove(sample.payload_ptr, data.ctypes.data, data.nbytes)
        delivered = sample.assume_init().send()
        self._notifier.notify()
        self.seq += 1
        self.next_sample += n
        return delivered


    def linger(self, seconds: float = LINGER_S) -> None:
        """Stays a moment after the last frame: a subscriber maps the publisher's shared
        memory when it next reads, and the memory goes away with this process."""
        if self.seq > 0:
            time.sleep(seconds)


def frames_of(samples: np.ndarray, frame_samples: int):
    """The (channels, frame_samples) blocks of a (channels, samples) array, the last one
    shorter when the length is not a multiple."""
    for start in range(0, samples.shape[1], frame_samples):
        yield samples[:, start : start + frame_samples]


def main(argv: Optional[list] = None) -> int:
    """``rotorwatch-publish``: replays a ``.npy`` recording into a stream."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--stream", required=True, help="stream name: the service is rotorwatch/<stream>")
    p.add_argument("--npy", required=True, help="array of shape (channels, samples) or (samples,)")
    p.add_argument("--fs", type=float, required=True, help="sample rate, Hz")
    p.add_argument("--rpm", type=float, help="shaft speed to put in every header, r/min")
    p.add_argument("--frame-samples", type=int, default=1024, help="samples per channel per frame")
    p.add_argument(
        "--rate",
        choices=["realtime", "max"],
        default="realtime",
        help="one frame when its last sample would have been measured, or as fast as the subscribers take them",
    )
    p.add_argument("--wait-for-subscriber", type=float, default=0.0, metavar="SECS")
    a = p.parse_args(argv)
    samples = np.load(a.npy)
    if samples.ndim == 1:
        samples = samples[np.newaxis, :]
    if a.frame_samples < 1:
        p.error("--frame-samples must be at least 1")
    publisher = FramePublisher(
        a.stream,
        samples.shape[0],
        a.fs,
        max_samples_per_channel=a.frame_samples,
        block=a.rate == "max",
    )
    if a.wait_for_subscriber > 0 and not publisher.wait_for_subscriber(a.wait_for_subscriber):
        print(f"no subscriber on rotorwatch/{a.stream} within {a.wait_for_subscriber} s", file=sys.stderr)
        return 1
    shaft_hz = a.rpm / 60.0 if a.rpm is not None else None
    t0 = time.monotonic()
    frames = 0
    for block in frames_of(samples, a.frame_samples):
        publisher.publish(block, shaft_speed_hz=shaft_hz)
        frames += 1
        if a.rate == "realtime":
            due = publisher.next_sample / a.fs - (time.monotonic() - t0)
            if due > 0:
                time.sleep(due)
    publisher.linger()
    print(
        json.dumps(
            {
                "stream": a.stream,
                "frames": frames,
                "samples_per_channel": publisher.next_sample,
                "channels": samples.shape[0],
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
