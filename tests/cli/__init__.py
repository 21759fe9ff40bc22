"""The command line, each command end to end."""
