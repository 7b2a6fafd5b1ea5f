"""Meta-World ML1 (reach, push, pick-place) and ML10 for chapter 2, on CPU MuJoCo.

Optional (``pip install 'jaxthesis[metaworld]'``): the modules import without it, and calls
that need it say how to install it.
"""
