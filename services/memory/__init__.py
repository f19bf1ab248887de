"""Interaction memory H_{t-1}: the last k cycles of scenes and gaze targets, served on memory/history."""
