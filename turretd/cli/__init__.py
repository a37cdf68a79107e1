"""The ``turretd`` command line."""
