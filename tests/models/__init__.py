"""Tests of pendid.models."""
