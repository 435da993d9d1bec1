"""mfswarm onboard package."""
