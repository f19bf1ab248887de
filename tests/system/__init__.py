"""Whole-system tests across processes and hosts."""
