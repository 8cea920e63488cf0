"""The `visreach` command line: every command, one spec-loading and --set path."""
