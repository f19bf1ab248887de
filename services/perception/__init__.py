"""Perception: from the colour, depth and audio of one cycle, the mark-indexed scene.

``models/`` holds the per-frame models (faces, face landmarks, body pose, person masks,
objects from depth, an optional ONNX detector), each behind a small interface with a
registry; ``tracker`` gives stable ids; ``marks`` draws the Set-of-Mark image; ``anchors``
turns masks and depth into 3-D points in the base frame; ``cycle`` collects one window of
frames and audio and builds the SceneObservation; ``node`` is the thin Zenoh wiring.
"""
