"""The user study as software: the browser game, its sessions, synthetic participants and the statistics."""

__all__ = ["bot", "bots", "browser", "game", "game_node", "keys", "play", "session", "study", "web"]
