"""Tests of pendid.report."""
