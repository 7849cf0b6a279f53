pytest_plugins = ["executive.testing"]
