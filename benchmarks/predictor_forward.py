"""Forward cost of the env's predictor network as the provider runs it (``InferenceCNN``'s
convolutions as numpy matrix products on the tiled raster, its head in numpy: ``provider._Convs`` /
``provider._Head``) for model options, against the default model with its convolutions in eager
torch (the provider before the numpy convolutions) measured in the same run.

Random weights and inputs (the cost does not depend on their values), batches of 1-6 targets as in
the env, one torch and one BLAS thread; the variants are called in turn, input by input, so a
change in the machine's load hits every variant alike. Prints the median time per call and its ratio
to the first row.

    PYTHONPATH=. python benchmarks/predictor_forward.py [--calls 100] [--rounds 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from pdrl.predictor.bev import planes_to_tiled
from pdrl.predictor.dataset import STATE_DIM
from pdrl.predictor.model import AttentionCNN, InferenceCNN
from pdrl.predictor.provider import _Convs, _Head
from pdrl.predictor.train import PredictorTrainConfig

VARIANTS = {
    "old default (state raw)": PredictorTrainConfig(state_hidden=0),
    "default (state encoder 64)": PredictorTrainConfig(),
    "default + track branch 8": PredictorTrainConfig(track_cols=8),
}
BEFORE = "default, torch convolutions"


def torch_convs(net: InferenceCNN):
    """The convolutions in eager torch with in-place ReLUs: the provider's path before ``_Convs``."""
    F = torch.nn.functional
    layers = [(getattr(net, f"w{i}"), getattr(net, f"b{i}"), st, pd) for i, (st, pd) in enumerate(net.conv_args)]

    def features(x: np.ndarray) -> np.ndarray:
        f = torch.from_numpy(x)
        for w, b, st, pd in layers:
            f = torch.relu_(F.conv2d(f, w, b, st, pd))
        return f.numpy()

    return features


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=100, help="inputs per round")
    ap.add_argument("--rounds", type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(1)
    threadpool_limits(1, user_api="blas")
    nets = {}
    for name, tc in {BEFORE: PredictorTrainConfig(), **VARIANTS}.items():
        torch.manual_seed(0)
        net = InferenceCNN(AttentionCNN(tc.model_config()).eval())
        head = _Head(net)
        if name == BEFORE:
            convs = torch_convs(net)
            nets[name] = lambda x, t, s, c=convs, h=head: h(c(x), s, x)
        else:
            convs = _Convs(net)
            nets[name] = lambda x, t, s, c=convs, h=head: h(c(t), s, x)
    tiles = _Convs(InferenceCNN(AttentionCNN(PredictorTrainConfig().model_config()).eval())).tiles
    rng = np.random.default_rng(0)
    shape = PredictorTrainConfig().bev.shape
    xs = []
    for b in rng.integers(1, 7, args.calls):
        x = rng.random((int(b), *shape), dtype=np.float32)
        xs.append((x, planes_to_tiled(x, tiles), rng.random((int(b), STATE_DIM), dtype=np.float32)))
    names = list(nets)
    times: dict[str, list[float]] = {k: [] for k in names}
    with torch.inference_mode():
        for x, t, s in xs[:20]:  # warm-up
            for k in names:
                nets[k](x, t, s)
        for r in range(args.rounds):
            for i, (x, t_in, s) in enumerate(xs):
                for j in range(len(names)):
                    k = names[(i + j + r) % len(names)]
                    t = time.perf_counter()
                    nets[k](x, t_in, s)
                    times[k].append(time.perf_counter() - t)
    base = float(np.median(times[names[0]]))
    for k in names:
        med = float(np.median(times[k]))
        print(f"{k:28s} {med * 1e3:6.3f} ms per call (median of {len(times[k])})  ratio {med / base:.3f}")


if __name__ == "__main__":
    main()
