"""Contracts shared by every RGS service: messages, codec, keys, bus, geometry, robot model."""
