"""``python -m sb3_convection.train``: train an algorithm from an RL-zoo style config (see
:mod:`sb3_convection.experiments.training`)."""

from sb3_convection.experiments.training import main

if __name__ == "__main__":
    main()
