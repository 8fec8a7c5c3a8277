"""Command-line programs: ``jaxsat-evaluate`` / ``evaluate.py`` and ``jaxsat-train`` / ``train.py``.

The top-level scripts in a checkout are thin wrappers around these modules; an installed
package has the same programs as console entry points.
"""
