"""Patient reports (PDF and HTML) and batch runs over many patients."""
