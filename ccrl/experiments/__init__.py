"""experiments layer"""
