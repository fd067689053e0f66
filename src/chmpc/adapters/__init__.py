"""The controller in other simulators: one sub-package per simulator, each an optional extra.

- :mod:`~chmpc.adapters.highway_env`: highway-env (``pip install 'chmpc[highway]'``): the CH
  controller drives the ego of highway-env's intersection, highway and merge roads against its
  IDM/MOBIL cars (state mapping, action mapping, dynamics mismatch, collision checks,
  campaigns).

Imports: core, engine, scenarios, eval and gym (the policy and its projection); nothing of
chmpc imports this package.
"""
