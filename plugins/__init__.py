"""Built-in device-concept plugins of igen (installed as ``igen_plugins``).

They register through the ``igen.concepts`` entry-point group exactly as a third-party package would.
"""
