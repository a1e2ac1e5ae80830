"""GST's simulated data (chapter 3): SimDial gold dialogs and the out-of-domain unlabeled images."""
