"""The ``dexgen`` command and what the ``gqcnn`` command shares with it."""
