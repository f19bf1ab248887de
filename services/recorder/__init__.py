"""The recorder: every sample under ``rgs/<robot>/**`` into an MCAP file and/or a live Foxglove view."""
