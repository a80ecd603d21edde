"""sapi-sumo: SUMO intersection simulations -> SAPI training data -> trained predictors."""

__version__ = "0.1.0"
