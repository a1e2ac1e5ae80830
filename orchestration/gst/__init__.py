"""The GST job's config, stages, report and presets; the entry point is orchestration/gst_iter.py."""
