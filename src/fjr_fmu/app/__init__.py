"""The command line, the run summary, the figures, the system file and studies."""
