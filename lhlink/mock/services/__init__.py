"""CRTP services, one module per port: each handles a request and returns its replies."""
