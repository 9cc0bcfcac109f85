"""The routers of the service: compensation, analysis, catalogs, meta."""
