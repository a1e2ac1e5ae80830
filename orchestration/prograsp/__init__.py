"""The PROGrasp job's config, stages, report, presets and ``ela grasp`` (entry point: prograsp_eval.py)."""
