"""The `dashvo` command: argument parsing and the subcommands. Only this package prints."""
