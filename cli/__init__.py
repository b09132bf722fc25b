"""The ``seasnake`` command line: thin typer commands over ``common`` and ``services``."""
