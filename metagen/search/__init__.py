"""The search: the cheap tier on arrays (screen), inverse design (inverse), design
maps (maps), FE in the loop (verify), and the FE data over the search domain with the
surrogate's fit (fe_data, surrogate_fit).
"""
