"""The demos behind ``rh-ddp demo``: each solves HS-DDP and RH-DDP, evaluates both, and writes figures."""
