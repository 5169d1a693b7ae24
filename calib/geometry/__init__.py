"""Geometry core: SE(3), camera models, PnP, visibility, metrics (numpy); torch_ops for the network."""
