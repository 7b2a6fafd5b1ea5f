"""Chapter 2: the decision-transformer family, its prompts, training and zero-shot evaluation.

``model`` (the transformer and the five prompts), ``losses`` (eq. 2.4), ``data`` (padded device
arrays, segment and prompt sampling), ``train`` (Algorithm 1), ``evaluate`` (Algorithm 2: a
jitted scan for MJX suites, a host loop over a VectorEnv for Meta-World), ``config`` and
``study`` (``jaxthesis dt``), ``tables`` (the chapter's tables), ``figures`` (figures 2.2, B.1).
"""
