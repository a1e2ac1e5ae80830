"""The PROGrasp job's stages, report, presets and ``ela grasp``; its entry point is prograsp_eval.py."""
