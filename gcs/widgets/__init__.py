"""The ground station's widgets."""
