"""Offline trajectory datasets of chapter 2: generate, store, load, validate.

- :mod:`~jaxthesis.datasets.generate`: ``generate(suite, quality, ...)``, resumable, with
  progress, on every core;
- :mod:`~jaxthesis.datasets.storage`: the on-disk layout (and why it is not Minari);
- :mod:`~jaxthesis.datasets.dataset`: ``load_dataset`` (validated) and the normalised score;
- :mod:`~jaxthesis.datasets.registry`: the suites by name.
"""
