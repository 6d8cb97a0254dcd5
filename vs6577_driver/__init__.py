"""VS-6577 driver: servo model, b-CAP protocol and serial transport (pure code), and the driver node."""
