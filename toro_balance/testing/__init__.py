"""Robots for tests, benchmarks and examples (not part of the controller): a legged robot
built in code with any number of legs (:mod:`toro_balance.testing.synthetic`)."""
