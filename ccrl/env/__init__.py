"""env layer"""
