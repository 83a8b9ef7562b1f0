"""jaxcreep."""
