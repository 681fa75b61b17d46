"""Train a DQN variant: ``python train.py --help`` (the same command as ``pdrl train``)."""

from pdrl.experiments.train import main

if __name__ == "__main__":
    raise SystemExit(main())
