"""The `ridge` command line: one module per subcommand, imported lazily so `--help` stays fast."""
