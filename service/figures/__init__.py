"""Pictures for people: skinning comparisons and manipulation scenes (matplotlib, headless).

Needs the ``figures`` extra (matplotlib); nothing in the service imports this package.
"""
