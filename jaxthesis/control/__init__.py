"""Contextual MJX control tasks of chapter 2 (Maze2D, Cheetah-Velocity, Ant-Direction): each a
family of MDPs indexed by a task parameter kept in the env state, never in the observation, so
all of a suite's tasks run as one compiled, vmapped program.

See :mod:`jaxthesis.control.registry` for the suites by name.
"""
