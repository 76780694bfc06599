"""The built-in node library: each module is a plugin like any user's."""
