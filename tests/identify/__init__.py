"""Tests of pendid.identify."""
