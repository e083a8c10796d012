# A rich progress bar on a terminal; one log line per epoch otherwise (no flooding).
progress:
  _target_: symlit.callbacks.progress_bar
