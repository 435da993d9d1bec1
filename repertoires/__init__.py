"""mfswarm repertoires package."""
