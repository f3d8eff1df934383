"""Integrity of a solution: gross input errors caught before the solve, and a whole-solution check after it.

- :mod:`fgnav.integrity.gnss_screen`: GNSS slips and gross errors before the graph exists;
- :mod:`fgnav.integrity.checks`: the status ``ok | degraded | failed`` of a solution, with its reasons;
- :mod:`fgnav.integrity.inflate`: reported sigmas scaled by the measured noise factor.

See docs/integrity.md.
"""
