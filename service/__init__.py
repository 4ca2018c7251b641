"""The cgahand engine: hand models, skinning, collision, gesture, rules and state.

Works on numpy arrays and plain dataclasses; never imports fastapi or pydantic.
"""
