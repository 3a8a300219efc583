"""Tests of pendid.effects."""
