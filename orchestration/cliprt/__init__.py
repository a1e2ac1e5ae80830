"""The CLIP-RT study's config, stages, report, presets and commands (entry point: cliprt_ablation.py)."""
