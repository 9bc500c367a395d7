"""labelbot dialogs: the pure interaction (gestures, spoken label, state machine). No I/O."""
