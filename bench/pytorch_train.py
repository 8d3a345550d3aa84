#!/usr/bin/env python3
"""FusionNet's training step in PyTorch on the CPU: the reference for `curbfuse bench train`.

The same network as curb-model's default FusionNet: 5 x (conv 3x3, stride 2, pad 1 -> ReLU)
24/36/48/64/64 on [N,1,225,225]; Leddar 4 x (Linear -> ReLU) 64/64/32/32 on [N,16]; concat
4128 -> FC 100 -> FC 50 -> FC 2; softmax cross-entropy; AdamW (lr 1e-3, weight decay 1e-4).
Synthetic batches, like the Rust benchmark. PyTorch is not a project dependency:

    python3 -m venv /tmp/torchvenv && /tmp/torchvenv/bin/pip install torch numpy
    /tmp/torchvenv/bin/python bench/pytorch_train.py --threads 2 --batch-size 32
"""
import argparse
import json
import statistics
import time

import torch
from torch import nn


class FusionNet(nn.Module):
    def __init__(self, branches="fusion", batchnorm=False,
                 conv=(24, 36, 48, 64, 64), ann=(64, 64, 32, 32), head=(100, 50)):
        super().__init__()
        self.branches = branches
        feat = 0
        if branches in ("fusion", "camera"):
            layers, c_in, side = [], 1, 225
            for c in conv:
                layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.ReLU()]
                if batchnorm:
                    layers.append(nn.BatchNorm2d(c))
                c_in, side = c, (side + 2 - 3) // 2 + 1
            self.cnn = nn.Sequential(*layers, nn.Flatten())
            feat += c_in * side * side
        if branches in ("fusion", "leddar"):
            layers, d_in = [], 16
            for w in ann:
                layers += [nn.Linear(d_in, w), nn.ReLU()]
                d_in = w
            self.ann = nn.Sequential(*layers)
            feat += d_in
        layers, d_in = [], feat
        for w in head:
            layers += [nn.Linear(d_in, w), nn.ReLU()]
            d_in = w
        layers.append(nn.Linear(d_in, 2))
        self.head = nn.Sequential(*layers)

    def forward(self, image, leddar):
        feats = []
        if self.branches in ("fusion", "camera"):
            feats.append(self.cnn(image))
        if self.branches in ("fusion", "leddar"):
            feats.append(self.ann(leddar))
        return self.head(torch.cat(feats, 1) if len(feats) > 1 else feats[0])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--branches", default="fusion", choices=["fusion", "camera", "leddar"])
    ap.add_argument("--batchnorm", action="store_true")
    ap.add_argument("--channels-last", action="store_true", help="NHWC memory format")
    ap.add_argument("--json", help="also write the numbers as JSON")
    a = ap.parse_args()

    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = FusionNet(a.branches, a.batchnorm)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4, eps=1e-8)
    loss_fn = nn.CrossEntropyLoss()
    n = a.batch_size
    image = torch.rand(n, 1, 225, 225) * 2 - 1
    leddar = torch.rand(n, 16) * 2 - 1
    labels = torch.arange(n) % 2
    if a.channels_last:
        net = net.to(memory_format=torch.channels_last)
        image = image.contiguous(memory_format=torch.channels_last)

    fw, bw, op, tot = [], [], [], []
    for i in range(a.warmup + a.steps):
        t0 = time.perf_counter()
        loss = loss_fn(net(image, leddar), labels)
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        if i >= a.warmup:
            fw.append(t1 - t0)
            bw.append(t2 - t1)
            op.append(t3 - t2)
            tot.append(t3 - t0)
    net.eval()
    inf = []
    with torch.no_grad():
        for i in range(a.warmup + a.steps):
            t0 = time.perf_counter()
            net(image, leddar)
            if i >= a.warmup:
                inf.append(time.perf_counter() - t0)
    med = statistics.median
    res = {
        "torch": torch.__version__,
        "batch": n,
        "threads": torch.get_num_threads(),
        "forward_ms": med(fw) * 1e3,
        "backward_ms": med(bw) * 1e3,
        "optim_ms": med(op) * 1e3,
        "step_ms": med(tot) * 1e3,
        "images_per_s": n / med(tot),
        "infer_images_per_s": n / med(inf),
    }
    print(
        f"pytorch {res['torch']} train step, {a.branches} bn={a.batchnorm} "
        f"(batch {n}, {res['threads']} threads): {res['images_per_s']:.1f} images/s "
        f"({res['step_ms']:.1f} ms/step: forward+loss {res['forward_ms']:.1f}, "
        f"backward {res['backward_ms']:.1f}, optimizer {res['optim_ms']:.1f}); "
        f"inference {res['infer_images_per_s']:.1f} images/s"
    )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
