"""training layer"""
