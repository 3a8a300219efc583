"""Tests of pendid.diagnose."""
