"""The part: its contour (contour), the carved solid (carve, measure) and whether it
prints (printability). Importing this package loads nothing heavy.
"""
