"""Tests of pendid.plotting."""
