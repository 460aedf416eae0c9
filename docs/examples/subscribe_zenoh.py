"""Subscribe to a running topology's topic over the network, with zenoh's Python bindings.

    pip install eclipse-zenoh==1.10.2
    runtime up topology/mass_spring_hosts.yaml --host robot &     # a topology with hosts
    python docs/examples/subscribe_zenoh.py tcp/127.0.0.1:7611 mass_spring_hosts sensor measurement 20

Connects to a node's endpoint (`runtime check FILE` lists them) and prints the position
measurements the `sensor` actor publishes (type `rt.Scalar`). Only topics that cross hosts are
published on zenoh. Each sample's payload is the message's bytes (layouts in docs/messages.md),
its encoding `application/octet-stream;<type name>`, and its attachment 17 bytes: publisher id
(u64), sequence number (u64), flags (u8, bit 0: a replay of the last value for a late joiner).
With TLS, add the certificate settings shown in docs/hosts.md; access control admits only the
topology's hosts' certificates.
"""

import json
import struct
import sys
import threading

import zenoh


def main() -> int:
    endpoint, topology, actor, port = sys.argv[1:5]
    count = int(sys.argv[5]) if len(sys.argv) > 5 else 10
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    done = threading.Event()
    lock = threading.Lock()
    seen = []

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            if len(seen) >= count:
                return  # zenoh may call back again before the subscriber is undeclared
            show(sample)

    def show(sample: zenoh.Sample) -> None:
        payload = bytes(sample.payload.to_bytes())
        stamp_ns, seq, source, value = struct.unpack("<QQQd", payload)
        attachment = bytes(sample.attachment.to_bytes()) if sample.attachment else b""
        publisher, wire_seq, flags = struct.unpack("<QQB", attachment)
        seen.append(value)
        print(f"{sample.key_expr} {sample.encoding} seq={seq} wire_seq={wire_seq} "
              f"t={stamp_ns / 1e9:.3f}s value={value:+.4f}", flush=True)
        if len(seen) >= count:
            done.set()

    with zenoh.open(config) as session:
        key = f"rt/{topology}/{actor}/{port}"
        subscriber = session.declare_subscriber(key, on_sample)
        ok = done.wait(timeout=30)
        subscriber.undeclare()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
