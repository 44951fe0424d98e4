"""Write data/w0_incremental.npz: the readings study's incremental (newrb-like) W(0), grown
node by node until the training MSE meets the goals 0.1 / 0.15 (at most --max-nodes).

    python scripts/make_w0_incremental.py --out src/ehaarm/data/w0_incremental.npz
"""

import argparse
import shlex
import sys

import jax

jax.config.update("jax_enable_x64", True)

from ehaarm import (
    __version__,  # noqa: E402
    pretrain_incremental,  # noqa: E402
    save_weights,  # noqa: E402
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-nodes", type=int, default=300)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    nets, weights, meta = pretrain_incremental(max_nodes=a.max_nodes)
    meta["package_version"] = __version__
    meta["command"] = "python " + " ".join(shlex.quote(x) for x in sys.argv)
    save_weights(a.out, nets, weights, meta)
    m = meta["mse"]
    print(f"nodes {meta['nodes']}, train MSE {m['train_norm']}, held-out {m['val_norm']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
