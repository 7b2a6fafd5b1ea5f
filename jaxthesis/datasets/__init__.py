"""Offline trajectory datasets of chapter 2: generate, store, load, validate."""
