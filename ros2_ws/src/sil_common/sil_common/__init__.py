"""Shared contract, parameters, model, CDR codec and node helpers of the SIL graph."""
