"""dobdrive ego agent: vehicle models, discretisation, controllers and path geometry.

Nothing in this package reads files or the working directory at import time.
"""
