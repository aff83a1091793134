"""The ``biped`` command: one thin module per subcommand over the library (main.py builds the parser)."""
