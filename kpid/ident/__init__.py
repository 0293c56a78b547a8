"""Actuator identification for the wrench estimator (``kpid identify``).

- :mod:`kpid.ident.excitation` — the slow multi-sine excitation of both arms, with dwells;
- :mod:`kpid.ident.collect` — runs it through the backend interface and records LowState;
- :mod:`kpid.ident.dynamics` — model torque of the recorded motion (Pinocchio RNEA);
- :mod:`kpid.ident.fit` — linear least squares of the estimator's efficiency/friction model;
- :mod:`kpid.ident.identify` — the whole chain, on a backend or on the embedded simulator;
- :mod:`kpid.ident.report` — the ``[estimator]`` TOML snippet and the JSON summary.
"""
