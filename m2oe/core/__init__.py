"""Backend-agnostic learning: the locomotion task, the policies, PPO and the runner.

Nothing in this package imports newton or warp; simulators are reached only through
:mod:`m2oe.backends.base`.  Import the sub-modules you need (``m2oe.core.learn.policies``, …): this file
stays empty so that importing one of them does not pull in the rest.
"""
