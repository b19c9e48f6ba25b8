"""Plotly figure builders: pure functions, no Streamlit, used by the pages and the CLI."""
