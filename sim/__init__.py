"""mfswarm sim package."""
