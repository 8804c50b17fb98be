"""Wire and scenario formats: pydantic scenario and message models (scenario.py,
messages.py), the msgpack codec (codec.py) and the Zenoh key expressions (keys.py)."""
