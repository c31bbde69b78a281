"""Benchmark a network of your own from Python, then from the command line.

    python examples/evaluate_my_network.py [--trials 1] [--out my_run]

The ``if __name__ == "__main__":`` guard is required: the benchmark's workers are *spawned* processes that import
this script again, and without the guard each of them would start the evaluation anew.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # my_network / my_policy importable here and in workers

from my_network import factory  # noqa: E402
from my_policy import TallestPoint  # noqa: E402

import grasp_sim  # noqa: E402
from grasp_sim.networks import save_checkpoint  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--out", default="my_run")
    args = ap.parse_args()
    out = Path(args.out)

    # 1. an (nn.Module, NetworkSpec) pair, straight from memory (train it first, of course)
    module, spec = factory()
    ev = grasp_sim.evaluate((module, spec), protocol="ci_single", trials=args.trials, workers=2, out=out / "pair")
    print(f"pair: success {ev.success_rate:.1%} over {len(ev.records)} attempts; key {ev.identity['policy_key']}")

    # 2. the same weights as a checkpoint (state_dict + manifest), by path: what `--policy network:...` loads
    weights = out / "my_net.pt"
    save_checkpoint(module, spec, weights, training_data="untrained example", notes="examples/my_network.py")
    ev2 = grasp_sim.evaluate(f"network:{weights}", protocol="ci_single", trials=args.trials, workers=2,
                             out=out / "checkpoint")
    print(f"checkpoint: success {ev2.success_rate:.1%}; weights sha256 {ev2.identity['weights_sha256'][:12]}...")

    # 3. a Policy object of your own
    ev3 = grasp_sim.evaluate(TallestPoint(), protocol="ci_single", trials=args.trials, workers=2, out=out / "policy")
    print(f"policy: success {ev3.success_rate:.1%}")
    print(ev3.report_markdown().split("## Per scene")[0])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
