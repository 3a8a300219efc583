"""Tests of pendid.estimate."""
