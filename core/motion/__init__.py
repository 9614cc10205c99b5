"""core.motion"""
