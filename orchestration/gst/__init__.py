"""The GST job's stages, report and presets; the entry point is orchestration/gst_iter.py."""
