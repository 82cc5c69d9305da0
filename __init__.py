"""Foot Contact Physics: Blender extension entry point (registers `addon`)."""


def register() -> None:
    from . import addon

    addon.register()


def unregister() -> None:
    from . import addon

    addon.unregister()
