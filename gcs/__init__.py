"""mfswarm gcs package."""
