from robotxr1_cli.cli import main

main()
