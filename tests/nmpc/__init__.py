"""Tests of pendid.nmpc."""
