"""The CLIP-RT study's report, presets and commands; the entry point is orchestration/cliprt_ablation.py."""
