"""Tests of pendid.commands."""
