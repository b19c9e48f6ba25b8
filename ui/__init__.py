"""Streamlit-side helpers shared by every page: the sidebar (``sidebar``) and the cache layer (``cache``).

Nothing numerical lives here; the numbers come from :mod:`ibe_core.service`.
"""
