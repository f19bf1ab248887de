"""Gaze reasoning: prompt synthesis, an OpenAI-compatible VLM client, the rule reasoner and the
reasoner service; the observation-level scenario simulator and the H1–H4 benchmark suite."""
