"""The platform's ``ela`` commands: the local cluster, the UI, the monitor and CLIP pretraining."""
