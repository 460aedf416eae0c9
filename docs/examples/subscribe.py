"""Subscribe to a running topology's topic from Python, through iceoryx2's Python bindings.

    pip install iceoryx2==0.10.0
    runtime up topology/mass_spring_nodes.yaml &         # any topology split over nodes
    python docs/examples/subscribe.py mass_spring_nodes sensor measurement 20

Prints the position measurements the `sensor` actor publishes (type `rt.Scalar`). The layouts
below follow docs/messages.md; other message types work the same way.
"""

import ctypes
import sys
import time

import iceoryx2 as iox2


class Header(ctypes.Structure):
    _fields_ = [("stamp_ns", ctypes.c_uint64), ("seq", ctypes.c_uint64), ("source", ctypes.c_uint64)]


class Scalar(ctypes.Structure):
    """`rt.Scalar`: header, then one f64."""

    _fields_ = [("header", Header), ("value", ctypes.c_double)]

    @staticmethod
    def type_name() -> str:
        return "rt.Scalar"


class Envelope(ctypes.Structure):
    """`rt.Envelope`: the iceoryx2 user header of every message sample."""

    _fields_ = [
        ("stamp_mono_ns", ctypes.c_uint64),
        ("seq", ctypes.c_uint64),
        ("publisher", ctypes.c_uint64),
        ("origin_mono_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "rt.Envelope"


def main() -> int:
    topology, actor, port = sys.argv[1:4]
    wanted = int(sys.argv[4]) if len(sys.argv) > 4 else 10
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    service = (
        node.service_builder(iox2.ServiceName.new(f"rt/{topology}/{actor}/{port}"))
        .publish_subscribe(Scalar)
        .user_header(Envelope)
        .open()
    )
    subscriber = service.subscriber_builder().create()
    got = 0
    deadline = time.monotonic() + 10.0
    while got < wanted and time.monotonic() < deadline:
        sample = subscriber.receive()
        if sample is None:
            time.sleep(0.001)
            continue
        m = Scalar.from_buffer_copy(sample.payload().contents)
        # Release the sample at once: the runtime's services lend one sample per subscriber.
        sample.delete()
        print(f"seq {m.header.seq} t {m.header.stamp_ns / 1e9:.3f} s value {m.value:.6f}")
        got += 1
    return 0 if got == wanted else 1


if __name__ == "__main__":
    sys.exit(main())
