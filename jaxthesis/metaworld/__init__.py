"""Meta-World ML1 (reach, push, pick-place) and ML10 for chapter 2, on CPU MuJoCo.

- :mod:`~jaxthesis.metaworld.tasks`: the suites ``ml1-reach``, ``ml1-push``,
  ``ml1-pick-place``, ``ml10``: task indices, fixed splits, target-position parameters;
- :mod:`~jaxthesis.metaworld.vector_env`: :class:`VectorEnv`, batched stepping of many CPU envs
  in worker processes (the decision transformer's evaluation interface);
- :mod:`~jaxthesis.metaworld.experts`: the scripted experts fed the true target, episodes;
- :mod:`~jaxthesis.metaworld.collect`: the datasets' ``collect_task`` and the task-dropping rule.

Meta-World (``pip install 'jaxthesis[metaworld]'``) is optional: these modules import without
it, and calls that need it raise an ImportError saying how to install it.
"""
