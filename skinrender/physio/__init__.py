"""Physiology: pulse waveforms (template, sine, variability, recordings) and the pulse-to-blood model."""
