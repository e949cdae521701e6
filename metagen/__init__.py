"""metagen: design, check and virtually test the Poynting cylinder metamaterial.

Quantities are named after Ghorbani et al., *Inverted and programmable Poynting effects in
metamaterials*: delta_b (buckling onset), delta_c (self-contact onset), G_n (Poynting
modulus), G_s (shear modulus), theta_c (contact tilt). Lengths are in mm unless a name says
otherwise.
"""


def __getattr__(name: str):
    # the version is read from the installed metadata only when asked for: importlib.metadata
    # costs ~20 ms, a tenth of a quick command
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("metagen")
        except PackageNotFoundError:  # running from a source tree without installing
            return "0.0.0+unknown"
    raise AttributeError(f"module 'metagen' has no attribute {name!r}")
