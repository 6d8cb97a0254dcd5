"""The nodes' shared rclpy runtime, one idea a module: ``qos``, ``params``, ``base`` (the node
class every vs6577 node derives from), ``runtime`` (executor, main loop, signals),
``diagnostics`` and ``clock``. Only node modules import these (they import rclpy)."""
