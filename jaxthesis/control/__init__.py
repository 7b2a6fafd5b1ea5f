"""Contextual MJX control tasks of chapter 2: task parameters live in the env state, so a
suite's tasks run as one vmapped program (:mod:`jaxthesis.control.registry`).
"""
