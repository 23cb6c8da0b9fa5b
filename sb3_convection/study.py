"""``python -m sb3_convection.study``: plan, run and report training studies (see
:mod:`sb3_convection.experiments.study`)."""

from sb3_convection.experiments.study import main

if __name__ == "__main__":
    main()
