"""metagen: design, check and virtually test the Poynting cylinder metamaterial.

Quantities are named after Ghorbani et al., *Inverted and programmable Poynting effects in
metamaterials*: delta_b (buckling onset), delta_c (self-contact onset), G_n (Poynting
modulus), G_s (shear modulus), theta_c (contact tilt). Lengths are in mm unless a name says
otherwise.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("metagen")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"
