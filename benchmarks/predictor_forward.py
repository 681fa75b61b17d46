"""Forward cost of the env's predictor network as the provider runs it (``InferenceCNN``'s
convolutions in torch, its head in numpy: ``provider._conv_stack`` / ``provider._Head``) for model
options, against the old default measured in the same run.

Random weights and inputs (the cost does not depend on their values), batches of 1-6 targets as in
the env, one torch thread; the variants are called in turn, input by input, so a change in the
machine's load hits every variant alike. Prints the median time per call and its ratio to the old
default (state vector joined raw, no track branch).

    PYTHONPATH=. python benchmarks/predictor_forward.py [--calls 100] [--rounds 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from pdrl.predictor.dataset import STATE_DIM
from pdrl.predictor.model import AttentionCNN, InferenceCNN
from pdrl.predictor.provider import _conv_stack, _Head
from pdrl.predictor.train import TrainConfig

VARIANTS = {
    "old default (state raw)": TrainConfig(state_hidden=0),
    "default (state encoder 64)": TrainConfig(),
    "default + track branch 8": TrainConfig(track_cols=8),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=100, help="inputs per round")
    ap.add_argument("--rounds", type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(1)
    nets = {}
    for name, tc in VARIANTS.items():
        torch.manual_seed(0)
        net = InferenceCNN(AttentionCNN(tc.model_config()).eval())
        convs, head = _conv_stack(net), _Head(net)
        nets[name] = lambda x, s, c=convs, h=head: h(c(x).numpy(), s.numpy(), x.numpy())
    rng = np.random.default_rng(0)
    shape = TrainConfig().bev.shape
    xs = [(torch.rand(int(b), *shape), torch.rand(int(b), STATE_DIM)) for b in rng.integers(1, 7, args.calls)]
    names = list(nets)
    times: dict[str, list[float]] = {k: [] for k in names}
    with torch.inference_mode():
        for x, s in xs[:20]:  # warm-up
            for k in names:
                nets[k](x, s)
        for r in range(args.rounds):
            for i, (x, s) in enumerate(xs):
                for j in range(len(names)):
                    k = names[(i + j + r) % len(names)]
                    t = time.perf_counter()
                    nets[k](x, s)
                    times[k].append(time.perf_counter() - t)
    base = float(np.median(times[names[0]]))
    for k in names:
        med = float(np.median(times[k]))
        print(f"{k:28s} {med * 1e3:6.3f} ms per call (median of {len(times[k])})  ratio {med / base:.3f}")


if __name__ == "__main__":
    main()
