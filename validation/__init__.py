"""The validation cases, one folder each (``<case>/case.py``, its README and reference data); installed as
package data of ``warp_sphdem.validation_cases`` and run by ``warp-sphdem validate``
(:mod:`warp_sphdem.validate`)."""
