"""Analyses that compare the two techniques: the weights model and its report, the rendered weight check and the
outside observer (rPPG networks trained on real people)."""
