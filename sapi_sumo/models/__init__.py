"""The model zoo: the contract (base), SAPI, the baselines, and the registry."""
