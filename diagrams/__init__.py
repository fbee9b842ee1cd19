"""Diagram builders, scenarios, the command line and figure runners."""
