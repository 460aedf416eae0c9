#!/usr/bin/env python3
"""The Python peer of `actors/benches/ground_robot.rs`: the ground robot's ConvNet -> LSTM
steering policy in PyTorch, on the same CPU, with the same weights, timed per decision.

The Rust bench writes `policy.safetensors` (the policy file the trainer writes: `conv.net.*`
Conv1d layers, `head.net.0.*` the feature layer, `seq.lstm.*` / `seq.head.*` the LSTM and its
head) and `scans.f32` (the scans, 1081 float32 ranges each) into `--dir` and starts this script.
It prints a versions line, then `P50_US P99_US CHECKSUM`: the median and 99th percentile of one
decision (normalise the scan, the convolutions with ReLU and max pooling, the feature layer
with ReLU, one LSTM step with its state kept, the argmax), one thread, `torch.no_grad`, and the
sum of the chosen classes (the Rust bench checks it against its own). Never run by CI.
"""

import argparse
import platform
import sys
import time

try:
    import numpy as np
    import safetensors.torch
    import torch
    from torch import nn
except ImportError as e:  # the Rust bench prints the last stderr line
    print(f"cannot import the Python peer's packages: {e}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", required=True)
    ap.add_argument("--channels", required=True)
    for k in ["kernel", "stride", "pool", "features", "hidden", "beams"]:
        ap.add_argument(f"--{k}", type=int, required=True)
    ap.add_argument("--max-range", type=float, default=10.0)
    a = ap.parse_args()
    torch.set_num_threads(1)
    t = safetensors.torch.load_file(f"{a.dir}/policy.safetensors")
    chans = [1] + [int(c) for c in a.channels.split(",")]
    layers = []
    for k in range(len(chans) - 1):
        conv = nn.Conv1d(chans[k], chans[k + 1], a.kernel, a.stride)
        conv.weight.data = t[f"conv.net.{3 * k}.weight"]
        conv.bias.data = t[f"conv.net.{3 * k}.bias"]
        layers += [conv, nn.ReLU(), nn.MaxPool1d(a.pool)]
    convnet = nn.Sequential(*layers).eval()
    feature = nn.Linear(t["head.net.0.weight"].shape[1], a.features)
    feature.weight.data = t["head.net.0.weight"]
    feature.bias.data = t["head.net.0.bias"]
    cell = nn.LSTMCell(a.features, a.hidden)
    cell.weight_ih.data = t["seq.lstm.weight_ih_l0"]
    cell.weight_hh.data = t["seq.lstm.weight_hh_l0"]
    cell.bias_ih.data = t["seq.lstm.bias_ih_l0"]
    cell.bias_hh.data = t["seq.lstm.bias_hh_l0"]
    head = nn.Linear(a.hidden, t["seq.head.weight"].shape[0])
    head.weight.data = t["seq.head.weight"]
    head.bias.data = t["seq.head.bias"]
    scans = np.fromfile(f"{a.dir}/scans.f32", dtype=np.float32).reshape(-1, a.beams)
    print(f"torch {torch.__version__}, python {platform.python_version()}, 1 thread")
    times, checksum = [], 0
    with torch.no_grad():
        h = torch.zeros(1, a.hidden)
        c = torch.zeros(1, a.hidden)
        for s in scans:
            t0 = time.perf_counter()
            x = torch.from_numpy(s)
            x = torch.where(x == 0.0, torch.ones_like(x), torch.clamp(x / a.max_range, max=1.0))
            f = convnet(x.view(1, 1, -1)).flatten(1)
            f = torch.relu(feature(f))
            h, c = cell(f, (h, c))
            cls = int(torch.argmax(head(h), dim=1))
            times.append(time.perf_counter() - t0)
            checksum += cls
    us = np.array(times) * 1e6
    print(f"{np.percentile(us, 50):.3f} {np.percentile(us, 99):.3f} {checksum}")


if __name__ == "__main__":
    main()
