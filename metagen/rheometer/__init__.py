"""The virtual rheometer: the paper's experiments run on a tier, written as CSV and
PNG (spring: on the spring model).
"""
