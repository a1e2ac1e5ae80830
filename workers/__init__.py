"""The roles of the distributed system: each a plain class with a Ray actor wrapper."""
