"""Validation of the noise-term estimators over many seeds (``make validate``; not part of ``make test``)."""
