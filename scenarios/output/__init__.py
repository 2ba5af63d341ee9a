"""What leaves a run: files written atomically, progress on the terminal, trace files, plots and the
rerun recordings (written, streamed live, viewed). Uses only the scenario core."""
