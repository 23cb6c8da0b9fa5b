"""``python -m sb3_convection.evaluate``: run a saved model and write its metrics as JSON (see
:mod:`sb3_convection.experiments.evaluation`)."""

from sb3_convection.experiments.evaluation import main

if __name__ == "__main__":
    main()
