"""The rig recording format (MCAP): writer, reader, importers of measured data, replay."""
