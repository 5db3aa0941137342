from imucal.cli import main

main()
