"""One-off studies behind the docs' study pages (``docs/studies/``): each is run as
``python -m studies.NAME`` and is no part of the product or of ``make bench``."""
