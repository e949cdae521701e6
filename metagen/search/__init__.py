"""The search: the cheap tier on arrays (screen), inverse design (inverse), design
maps (maps) and the fitted mapping's refit (mapping_fit).
"""
