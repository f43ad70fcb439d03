"""Data in and out: atomic outputs, EXR with headers, images and video (the bottom layer above errors).

Nothing here knows about pulses, skin or Mitsuba.
"""
