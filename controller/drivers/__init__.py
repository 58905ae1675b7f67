"""Drivers for real instruments: the serial/TCP ones that speak contracts.protocol."""
