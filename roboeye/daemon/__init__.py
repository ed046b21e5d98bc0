"""The roboeye daemon: one asyncio process that runs the arm, its task queue and its API."""
